"""Compile time: numba's inliner, made to copy and re-derive less for the kernels' helpers.

Every ``inline="always"`` call site makes numba's ``InlineWorker`` run the untyped pipeline on
the callee again (``run_untyped_passes``, which inlines the callee's own helpers the same way),
then copy the resulting IR twice in ``inline_ir``, each time block by block with a fresh
``copy.deepcopy`` memo. Every variable refers to the function's scope, which holds every
variable, so each block's copy copies the whole scope again: the cost grows with blocks x
variables. The integrator's closed loop, inlined at five sites with its helpers inlined into it,
spent about a third of its compile time in ``deepcopy`` (10.6 of 31.5 s, numba 0.68;
numba/numba#8989 and #9204 describe the same cost).

:func:`install` changes two things, for callees defined in ``eha`` only (any other code
compiled in the process goes through numba's own path):

* the copies of one ``inline_ir`` call share one memo, so that the scope and the objects the
  blocks share are copied once, as they are shared once in the callee (the stock copy splits
  the shared scope into equal copies, which numba then merges back by equality);
* a callee's untyped IR is derived once per process (and per compiler flags) and handed to
  every site, which copies it before changing anything, as it does a fresh one.

The inlined code is the same, and so is the machine code (the integrator's assembly, up to the
counter numba puts in a function's mangled name); ``tests/eha/test_pinned.py`` holds the
kernels' results to the last bit. ``EHA_STOCK_INLINER=1`` switches both off
(``benchmarks/bench_compile.py`` times both ways).
"""

from __future__ import annotations

import copy
import os
import weakref
from types import FunctionType, ModuleType
from typing import Any, Callable

from numba.core import inline_closurecall

_Worker = inline_closurecall.InlineWorker
# the unwrapped methods also when this module is imported again
_stock_inline_ir = getattr(_Worker.inline_ir, "__wrapped__", _Worker.inline_ir)
_stock_run_untyped_passes = getattr(_Worker.run_untyped_passes, "__wrapped__", _Worker.run_untyped_passes)


class _OneMemo(ModuleType):
    """Stands in for the ``copy`` module inside one ``inline_ir`` call: every ``deepcopy``
    shares one memo; anything else is the real module's."""

    def __init__(self) -> None:
        super().__init__("copy")
        self.memo: dict[int, Any] = {}

    def deepcopy(self, x: Any, memo: dict | None = None) -> Any:
        return copy.deepcopy(x, self.memo if memo is None else memo)

    def __getattr__(self, name: str) -> Any:
        return getattr(copy, name)


def _defined_in_eha(func: FunctionType) -> bool:
    module = getattr(func, "__module__", "") or ""
    return module == "eha" or module.startswith("eha.")


def _make_inline_ir(applies: Callable[[FunctionType], bool]) -> Callable:
    def inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=None):
        if not applies(getattr(callee_ir.func_id, "func", None)):
            return _stock_inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=arg_typs)
        # numba compiles under its global compiler lock, so no other thread sees the swap
        inline_closurecall.copy = _OneMemo()
        try:
            return _stock_inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=arg_typs)
        finally:
            inline_closurecall.copy = copy

    inline_ir.__wrapped__ = _stock_inline_ir
    return inline_ir


def _make_run_untyped_passes(applies: Callable[[FunctionType], bool]) -> Callable:
    derived: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def run_untyped_passes(self, func, enable_ssa=False):
        if self.locals or self.flags is None or not applies(func):
            return _stock_run_untyped_passes(self, func, enable_ssa)
        # per target and flags (numba's own hash of its flags covers their names only); the
        # stock method sets the caller's enable_ssa to the argument before it runs
        flags = tuple(sorted((k, repr(v)) for k, v in self.flags.values().items() if k != "enable_ssa"))
        by_flags = derived.setdefault(func, {})
        key = (id(self.targetctx), enable_ssa, flags)
        if key not in by_flags:
            by_flags[key] = _stock_run_untyped_passes(self, func, enable_ssa)
        self.flags.enable_ssa = enable_ssa
        return by_flags[key]

    run_untyped_passes.__wrapped__ = _stock_run_untyped_passes
    return run_untyped_passes


def install(applies: Callable[[FunctionType], bool] = _defined_in_eha) -> bool:
    """Inline the callees ``applies`` accepts (a Python function -> bool; default: the ones
    defined in ``eha``) with one copy memo per site and their untyped IR derived once. Returns
    whether it is installed: not with ``EHA_STOCK_INLINER=1``, nor where numba's inliner no
    longer copies through the ``copy`` module this replaces."""
    uninstall()
    if os.environ.get("EHA_STOCK_INLINER", "") not in ("", "0"):
        return False
    if getattr(inline_closurecall, "copy", None) is not copy:
        return False
    _Worker.inline_ir = _make_inline_ir(applies)
    _Worker.run_untyped_passes = _make_run_untyped_passes(applies)
    return True


def uninstall() -> None:
    """numba's own inliner again."""
    _Worker.inline_ir = _stock_inline_ir
    _Worker.run_untyped_passes = _stock_run_untyped_passes
