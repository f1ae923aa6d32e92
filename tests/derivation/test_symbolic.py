"""The model's CasADi Functions against the generated Python code they are built from.

Every bundle evaluated as a ``casadi.Function`` must give the generated code's
matrices (:class:`posforce.derivation.NumericModel`'s ``fn``) to 1e-12 at sampled
configurations, velocities and physical parameters.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from posforce.derivation import numeric_model
from posforce.derivation.symbolic import casadi_model

MODEL = numeric_model()
CASADI = casadi_model(MODEL)


def _vectors(n, scale):
    return st.lists(st.floats(-scale, scale, allow_nan=False), min_size=n, max_size=n).map(
        np.array)


PARAMS = st.fixed_dictionaries({
    "m1": st.floats(0.5, 5), "m2": st.floats(0.5, 5), "mc": st.floats(5, 50),
    "Ic": st.floats(0.5, 5), "l1": st.floats(0.1, 0.4), "l2": st.floats(0.5, 1.0),
    "d": st.floats(0.05, 0.3), "r": st.floats(0.05, 0.2), "l": st.floats(0.2, 0.6),
})


@settings(max_examples=25, deadline=None)
@given(q=_vectors(7, 3.0), dq=_vectors(7, 2.0), ddq=_vectors(7, 5.0), dw=_vectors(4, 2.0),
       z=_vectors(3, 2.0), params=PARAMS)
def test_every_bundle_on_casadi_is_the_generated_code(q, dq, ddq, dw, z, params):
    model = MODEL.with_params(**params)
    values = {"q": q, "dq": dq, "ddq": ddq, "dw": dw, "zr_d": z, "zr_dd": -z, "p": model.p}
    for name in CASADI.names:
        args = [values[a] for a in CASADI.args[name]]
        want = getattr(model.fn, name)(*args)
        got = CASADI.call(name, *args)
        assert len(got) == len(want), name
        for g, w in zip(got, want, strict=True):
            w = np.asarray(w, dtype=float)
            g = np.asarray(g, dtype=float).reshape(w.shape)
            scale = 1.0 + np.max(np.abs(w))
            assert np.max(np.abs(g - w)) <= 1e-12 * scale, name


def test_a_changed_entry_of_the_model_code_would_be_seen():
    # the comparison above reaches the code: a Function of another bundle disagrees
    q = np.linspace(-1, 1, 7)
    (ML,) = CASADI.call("reduced", q, np.zeros(4), MODEL.p)[:1]
    assert np.allclose(np.asarray(ML), MODEL.ML(q), rtol=1e-12, atol=1e-12)
    assert not np.allclose(np.asarray(ML), MODEL.ML(q + 0.1), rtol=1e-6, atol=1e-9)
