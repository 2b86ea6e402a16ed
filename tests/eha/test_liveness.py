"""eha._liveness: numba's liveness analysis on bit sets gives the same live sets as numba's.

Each test computes the live map both ways on the same blocks: those of the kernels' own code,
and every call a compile of a kernel with inlined helpers makes.
"""

from __future__ import annotations

import pytest
from numba.core import analysis, ir_utils
from numba.core.compiler import run_frontend

from eha import _liveness, _ssa, closed_loop, integrator, reference
from inlined_kernel import ARGUMENTS, make_kernel


def _both(blocks):
    cfg = analysis.compute_cfg_from_blocks(blocks)
    usedefs = analysis.compute_use_defs(blocks)
    return [compute(cfg, blocks, usedefs.usemap, usedefs.defmap)
            for compute in (_liveness._stock_compute_live_map, _liveness.compute_live_map)]


@pytest.mark.parametrize("function", [integrator.integrate, integrator._explicit_stages,
                                      closed_loop.closed_loop_rhs_at_inputs, reference.reference_series],
                         ids=lambda f: f.py_func.__name__)
@pytest.mark.parametrize("in_ssa", [False, True], ids=["frontend", "ssa"])
def test_same_live_sets_on_the_kernels_own_code(function, in_ssa):
    blocks = run_frontend(function.py_func).blocks
    if in_ssa:
        blocks = _ssa._run_ssa(blocks)
    stock, ours = _both(blocks)
    assert list(ours) == list(stock)  # the same blocks, in the same order
    assert ours == stock
    assert any(ours.values()) or len(blocks) == 1  # a loop or a branch carries variables


def test_same_live_sets_for_every_call_of_a_compile():
    kernel = make_kernel()
    calls = []

    def comparing(cfg, blocks, usemap, defmap):
        stock = _liveness._stock_compute_live_map(cfg, blocks, usemap, defmap)
        calls.append(_liveness.compute_live_map(cfg, blocks, usemap, defmap) == stock)
        return stock

    analysis.compute_live_map = ir_utils.compute_live_map = comparing
    try:
        assert [kernel(x0, k) for x0, k in ARGUMENTS] == [kernel.py_func(x0, k) for x0, k in ARGUMENTS]
    finally:
        _liveness.install()
    assert len(calls) > 5 and all(calls), calls


def test_installed_by_default_and_switched_off_by_the_environment(monkeypatch):
    assert analysis.compute_live_map is _liveness.compute_live_map
    monkeypatch.setenv("EHA_STOCK_LIVENESS", "1")
    try:
        assert _liveness.install() is False
        assert analysis.compute_live_map is ir_utils.compute_live_map is _liveness._stock_compute_live_map
    finally:
        monkeypatch.delenv("EHA_STOCK_LIVENESS")
        assert _liveness.install() is True
    assert ir_utils.compute_live_map is _liveness.compute_live_map
