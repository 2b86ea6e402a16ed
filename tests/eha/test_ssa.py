"""eha._ssa: numba's SSA reconstruction, visiting only the blocks that name each variable,
gives the same IR, name for name, for a fraction of the block rewrites.

Each test runs numba's own ``_run_ssa`` and ours on copies of the same blocks and compares the
IR they give as text (statements, variable names, phi nodes) and the function's scope.
"""

from __future__ import annotations

import copy
import io

import pytest
from numba.core import ir, ssa
from numba.core.compiler import run_frontend

from eha import _ssa, closed_loop, integrator, reference
from inlined_kernel import ARGUMENTS, make_kernel
from llvm_text import without_names as _without_names


def _dump(blocks: dict[int, ir.Block]) -> str:
    out = io.StringIO()
    for label, block in blocks.items():
        print(f"label {label}:", file=out)
        block.dump(file=out)
    return out.getvalue()


def _scope_names(blocks: dict[int, ir.Block]) -> list[str]:
    return sorted(next(iter(blocks.values())).scope.localvars._con)


class _CountRewrites:
    """How many blocks numba's block rewrite is handed, in all."""

    def __enter__(self):
        self.blocks, self._stock = 0, ssa._run_block_rewrite

        def counting(blocks, states, handler):
            self.blocks += len(blocks)
            return self._stock(blocks, states, handler)

        ssa._run_block_rewrite = counting
        return self

    def __exit__(self, *exc):
        ssa._run_block_rewrite = self._stock


def _both(blocks: dict[int, ir.Block]) -> tuple[tuple[str, list[str], int], tuple[str, list[str], int]]:
    """(IR text, scope's names, blocks rewritten) of numba's SSA and ours on copies of ``blocks``."""
    results = []
    for run_ssa in (_ssa._stock_run_ssa, _ssa._run_ssa):
        mine = copy.deepcopy(blocks)  # one memo: the blocks keep sharing one copied scope
        with _CountRewrites() as rewrites:
            fixed = run_ssa(mine)
        results.append((_dump(fixed), _scope_names(fixed), rewrites.blocks))
    return results[0], results[1]


@pytest.mark.parametrize("function", [integrator.integrate, integrator._explicit_stages,
                                      closed_loop.closed_loop_rhs_at_inputs, reference.reference_series],
                         ids=lambda f: f.py_func.__name__)
def test_same_ir_on_the_kernels_own_code(function):
    blocks = run_frontend(function.py_func).blocks
    (stock_ir, stock_names, stock_rewrites), (ours_ir, ours_names, ours_rewrites) = _both(blocks)
    assert "phi(" in stock_ir or function is not integrator.integrate  # it has loops to fix
    assert ours_ir == stock_ir
    assert ours_names == stock_names
    assert ours_rewrites <= stock_rewrites


def test_the_integrators_fix_rewrites_a_fraction_of_the_blocks():
    blocks = run_frontend(integrator.integrate.py_func).blocks
    (_, _, stock_rewrites), (_, _, ours_rewrites) = _both(blocks)
    assert ours_rewrites * 5 < stock_rewrites, (ours_rewrites, stock_rewrites)


def test_same_ir_and_code_on_what_a_compile_hands_it():
    seen = []

    def capturing(blocks):
        seen.append(copy.deepcopy(blocks))
        return _ssa._stock_run_ssa(blocks)

    kernel = make_kernel()
    ssa._run_ssa = capturing
    try:
        stock_results = [kernel(x0, k) for x0, k in ARGUMENTS]
    finally:
        _ssa.install()
    (stock_llvm,) = kernel.inspect_llvm().values()
    # the kernel's, its helpers inlined (and numba's overloads of min and max, compiled for it
    # unless an earlier test of the process compiled them)
    assert seen
    for blocks in seen:
        stock, ours = _both(blocks)
        assert ours[:2] == stock[:2]

    kernel = make_kernel()  # a fresh dispatcher, compiled through ours
    assert [kernel(x0, k) for x0, k in ARGUMENTS] == stock_results
    (ours_llvm,) = kernel.inspect_llvm().values()
    assert _without_names(ours_llvm) == _without_names(stock_llvm)


def test_installed_by_default_and_switched_off_by_the_environment(monkeypatch):
    assert ssa._run_ssa is _ssa._run_ssa
    monkeypatch.setenv("EHA_STOCK_SSA", "1")
    try:
        assert _ssa.install() is False
        assert ssa._run_ssa is _ssa._stock_run_ssa
    finally:
        monkeypatch.delenv("EHA_STOCK_SSA")
        assert _ssa.install() is True
    assert ssa._run_ssa is _ssa._run_ssa

