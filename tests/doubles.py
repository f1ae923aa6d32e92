"""Test doubles: a model with matrices replaced (``corrupted``), and a made-up run in the
data contract's shapes (``synthetic_run``, not a simulation)."""

from __future__ import annotations

import numpy as np
import rerun as rr


def synthetic_run(
    n: int = 2000, segments: int = 4, t_end: float = 20.0, adaptive: bool = False, seed: int = 0
) -> tuple[list[tuple[np.ndarray, dict[str, np.ndarray]]], dict]:
    """A made-up run in the data contract's shapes, for tests and demos (not a simulation).

    Returns ``(segments, static)``: a list of ``(t, signals)`` and the static metadata.
    The platform follows a circle, the arm keeps its tip on the floor.
    """
    rng = np.random.default_rng(seed)
    p = dict(l1=0.9, l2=1.0, m1=20.0, m2=20.0, mc=50.0, Ic=3.0, l=0.3, r=1.5, d=0.1, e=0.2, g=9.81)
    t_all = np.linspace(0.0, t_end, n)
    out = []
    for t in np.array_split(t_all, segments):
        x, y = 1.5 * np.sin(t) - 0.2 * np.exp(-t), 1.5 * np.cos(t) - 1.5 * np.exp(-t)
        theta = -t
        q1 = np.pi / 4 * (1 - np.cos(t)) + 0.1 * np.exp(-t)
        q2 = np.full_like(t, np.arcsin(-p["l1"] / p["l2"]))
        phi_l, phi_r = (1.5 + p["l"]) * t / p["r"], (1.5 - p["l"]) * t / p["r"]
        q = np.column_stack([x, y, theta, phi_l, phi_r, q1, q2])
        c, s = np.cos(theta), np.sin(theta)
        zeta = np.column_stack([x + p["e"] * c, y + p["e"] * s, q1])
        zeta_d = np.column_stack([1.5 * np.sin(t), 1.5 * np.cos(t), np.pi / 4 * (1 - np.cos(t))])
        e = zeta - zeta_d
        lam = 10.0 + 5.0 * np.exp(-2 * t) * np.cos(5 * t)
        z = np.zeros_like(t)
        base = np.column_stack([x + p["d"] * c, y + p["d"] * s, z])
        hinge = base + np.array([0.0, 0.0, p["l1"]])
        yaw = theta + q1
        tip = hinge + p["l2"] * np.column_stack(
            [np.cos(q2) * np.cos(yaw), np.cos(q2) * np.sin(yaw), np.sin(q2)]
        )
        u = np.column_stack([np.sin(t), np.cos(t), 0.5 * np.sin(2 * t), 196.0 + np.exp(-t)])
        sig = {
            "q": q,
            "dw": np.column_stack([np.cos(t), -np.sin(t), np.sin(t), z]),
            "zeta": zeta,
            "zeta_d": zeta_d,
            "e": e,
            "lambda_h": lam[:, None],
            "lambda_d": np.full((t.size, 1), 10.0),
            "e_lambda": (lam - 10.0)[:, None],
            "phi": (1e-6 * rng.standard_normal(t.size))[:, None],
            "u": u,
            "u_p": u + 0.01,
            "u_f": (lam - 10.0)[:, None],
            "a_hat": (p["m2"] * p["l2"] ** 2 / 3 * (1 - 0.5 * np.exp(-t)))[:, None]
            if adaptive
            else np.zeros((t.size, 0)),
            "V": (np.sum(e**2, axis=1) + 0.5 * (lam - 10.0) ** 2)[:, None],
            "p_centre": np.column_stack([x, y, z]),
            "p_base": base,
            "p_hinge": hinge,
            "p_tip": tip,
            "p_wheel_left": np.column_stack([x - p["l"] * s, y + p["l"] * c, z]),
            "p_wheel_right": np.column_stack([x + p["l"] * s, y - p["l"] * c, z]),
        }
        out.append((t, sig))
    tp = np.linspace(0.0, t_end, 400)
    static = {
        "case": "adaptive" if adaptive else "nonadaptive",
        "params": p,
        "gains": {"Kp": [1000.0] * 3, "Kd": [100.0] * 3, "Kf": [100.0]},
        "unknowns": ["b"] if adaptive else [],
        "scenario_text": "synthetic run (tests)\nzeta_d = (1.5 sin t, 1.5 cos t, pi/4 (1 - cos t))",
        "versions": {"numpy": np.__version__, "rerun-sdk": rr.__version__},
        "r": p["r"],
        "l": p["l"],
        "desired_path": np.column_stack([1.5 * np.sin(tp), 1.5 * np.cos(tp)]),
    }
    return out, static


class Corrupted:
    """A model-like object: the given attributes replaced, all others from ``base``."""

    def __init__(self, base, **overrides):
        object.__setattr__(self, "_base", base)
        object.__setattr__(self, "_overrides", dict(overrides))

    def __getattr__(self, name):
        overrides = object.__getattribute__(self, "_overrides")
        if name in overrides:
            return overrides[name]
        return getattr(object.__getattribute__(self, "_base"), name)

    def __setattr__(self, name, value):
        raise AttributeError("a corrupted model is read-only")

    def __repr__(self) -> str:
        names = ", ".join(sorted(object.__getattribute__(self, "_overrides")))
        return f"Corrupted({names})"


def corrupted(model=None, **overrides) -> Corrupted:
    """A copy of ``model`` (default: the derived model) with some matrices replaced.

    Example: ``corrupted(M, C=C_with_a_flipped_sign)``.
    """
    from posforce.verification.identities import default_model

    return Corrupted(default_model() if model is None else model, **overrides)
