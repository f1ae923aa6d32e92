"""The blocks' compiled kernels run without numba's reference counting, down to every call.

A kernel is compiled ``_nrt=False``; a function it calls keeps its own options, and one
compiled with reference counting increments and decrements every array it is handed
(an atomic operation each: a fifth of the right-hand side's time, by ``perf``, while the
laws and the linear algebra had it).  These tests list every compiled function of the
blocks' modules and of the generated model's ``_into`` variants, and check its options.
"""

from __future__ import annotations

import importlib
import pkgutil

import pytest
from numba import njit
from numba.core.registry import CPUDispatcher

import posforce.blocks as blocks_pkg
from posforce.blocks import kernels, linalg

#: the compiled functions that allocate, and so count references on purpose
ALLOCATING = {"posforce.blocks.force._z_m1_pinv", "posforce.blocks.position.lyapunov"}


def compiled_functions(model) -> dict[str, CPUDispatcher]:
    """Every numba function of the blocks' modules, the kernel module of ``model`` and the
    ``_into`` variants of its generated code, by qualified name."""
    found: dict[str, CPUDispatcher] = {}
    modules = [importlib.import_module(f"posforce.blocks.{m.name}")
               for m in pkgutil.iter_modules(blocks_pkg.__path__)]
    for mod in modules:
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                found[f"{mod.__name__}.{name}"] = obj
    kern = kernels.kernels(model)
    allocating = {f.__name__ for f in kernels._TEMPLATES if f.allocates}  # the tracer's
    for name, obj in vars(kern).items():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == kern.__name__:
            if name not in allocating:
                found[f"kernels.{name}"] = obj
    for name, obj in vars(model.jit).items():
        if isinstance(obj, CPUDispatcher) and name.endswith("_into"):
            found[f"model.{name}"] = obj
    return found


def counting(model) -> list[str]:
    """The compiled functions, allocating ones aside, that count references."""
    return sorted(name for name, f in compiled_functions(model).items()
                  if name not in ALLOCATING and f.targetoptions.get("_nrt", True) is not False)


def test_no_compiled_function_a_kernel_can_call_counts_references(model):
    names = compiled_functions(model)
    # the laws, the linear algebra, the kernels and the model's variants are all there
    for expected in ("posforce.blocks.linalg.solve", "posforce.blocks.position.position_law",
                     "kernels.plant_out", "kernels.reference_out", "model.plant_into",
                     "model.position_into", "model.tangent_into"):
        assert expected in names, expected
    assert counting(model) == []


def test_a_law_compiled_with_reference_counting_is_caught(model, monkeypatch):
    counted = njit(cache=False)(linalg.solve.py_func)
    monkeypatch.setattr(linalg, "solve", counted)
    assert counting(model) == ["posforce.blocks.linalg.solve"]


@pytest.mark.parametrize("name", sorted(ALLOCATING))
def test_the_allocating_functions_keep_their_counting(model, name):
    assert compiled_functions(model)[name].targetoptions.get("_nrt", True) is not False
