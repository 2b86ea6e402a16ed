"""eha._inlining: numba's inliner, with one copy memo per site and each callee's untyped IR
derived once, gives the same code for less work.

Each test compiles fresh functions (new dispatchers, no cache) with ``inline="always"``
helpers, once through numba's stock inliner and once through ours, and compares the LLVM IR
numba generates, the results, how many IR variables were deep-copied and how many times the
untyped pipeline ran on a callee.
"""

from __future__ import annotations

import numba
import pytest
from numba.core import bytecode, inline_closurecall, ir

from eha import _inlining
import inlined_kernel
from inlined_kernel import ARGUMENTS, make_kernel
from llvm_text import without_names as _without_names


class _Count:
    """Counts the calls of ``owner.name`` whose first argument ``counts``."""

    def __init__(self, owner, name, counts=lambda first: True):
        self.owner, self.name, self.counts, self.count = owner, name, counts, 0

    def __enter__(self):
        self._stock = getattr(self.owner, self.name)

        def counting(*args, **kwargs):
            self.count += bool(self.counts(args[0]))
            return self._stock(*args, **kwargs)

        setattr(self.owner, self.name, counting)
        return self

    def __exit__(self, *exc):
        setattr(self.owner, self.name, self._stock)


def _compile(applies):
    """(LLVM IR, results, Var copies, untyped pipeline runs on callees) of a fresh kernel
    through our inliner for the callees ``applies`` accepts, or numba's stock one
    (``applies=None``)."""
    try:
        if applies is None:
            _inlining.uninstall()
        else:
            assert _inlining.install(applies)
        kernel = make_kernel()
        # a callee's bytecode is read once per derivation of its untyped IR
        with (_Count(ir.Var, "__deepcopy__") as copies,
              _Count(bytecode.FunctionIdentity, "from_function", lambda f: f.__name__ in ("step", "limited")) as read):
            results = [kernel(x0, k) for x0, k in ARGUMENTS]
        (llvm,) = kernel.inspect_llvm().values()
    finally:
        _inlining.install()  # eha's default again
    return llvm, results, copies.count, read.count


def _test_local(func) -> bool:
    return func.__module__ == inlined_kernel.__name__


def test_same_code_and_results_with_far_fewer_copies_and_derivations():
    stock_llvm, stock_results, stock_copies, stock_derived = _compile(None)
    ours_llvm, ours_results, ours_copies, ours_derived = _compile(_test_local)
    assert ours_results == stock_results  # exactly
    assert _without_names(ours_llvm) == _without_names(stock_llvm)
    assert ours_copies * 3 < stock_copies, (ours_copies, stock_copies)
    # step is inlined at three sites and limited into each of them: 3 + 3 derivations; once each
    assert (stock_derived, ours_derived) == (6, 2)


def test_callees_outside_its_scope_take_numbas_path():
    _, _, stock_copies, stock_derived = _compile(None)
    _, _, untouched_copies, untouched_derived = _compile(lambda func: False)
    assert (untouched_copies, untouched_derived) == (stock_copies, stock_derived)


def test_installed_by_default_and_switched_off_by_the_environment(monkeypatch):
    assert inline_closurecall.InlineWorker.inline_ir is not _inlining._stock_inline_ir
    monkeypatch.setenv("EHA_STOCK_INLINER", "1")
    try:
        assert _inlining.install() is False
        assert inline_closurecall.InlineWorker.inline_ir is _inlining._stock_inline_ir
    finally:
        monkeypatch.delenv("EHA_STOCK_INLINER")
        assert _inlining.install() is True


def test_the_copy_module_is_restored_after_an_inlining_that_fails():
    @numba.njit(inline="always")
    def bad(x):
        return x.no_such_attribute

    @numba.njit
    def calls_bad(x):
        return bad(x)

    assert _inlining.install(lambda callee_ir: True)
    try:
        with pytest.raises(numba.core.errors.TypingError):
            calls_bad(1.0)
    finally:
        _inlining.install()
    assert inline_closurecall.copy is __import__("copy")
