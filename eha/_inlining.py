"""Compile time: numba's inliner copies a callee's IR with one deep copy per block; we give it one.

Every ``inline="always"`` call site makes numba's ``InlineWorker.inline_ir`` copy the callee's
IR twice, each time block by block with a fresh ``copy.deepcopy`` memo. Every variable refers to
the function's scope, which holds every variable, so each block's copy copies the whole scope
again: the cost grows with blocks x variables, and the integrator's closed loop, inlined at
five sites with its helpers inlined into it, spent about a third of its compile time in
``deepcopy`` (10.6 of 31.5 s, numba 0.68; numba/numba#8989 and #9204 describe the same cost).

:func:`install` makes the two copies of one ``inline_ir`` call share one memo, so that the
scope and the objects the blocks share are copied once, as they are shared once in the callee.
The copy has the same structure as the original (the stock copy splits the shared scope into
equal copies, which numba then merges back by equality), the inlined code is the same, and so
is the machine code: ``tests/eha/test_pinned.py`` holds the kernels' results to the last bit.
Only callees defined in ``eha`` get this; any other code compiled in the process goes through
numba's own path. ``EHA_STOCK_INLINER=1`` switches it off (``benchmarks/bench_compile.py``
times both).
"""

from __future__ import annotations

import copy
import os
from types import ModuleType
from typing import Any, Callable

from numba.core import inline_closurecall

# the unwrapped method also when this module is imported again
_stock_inline_ir = getattr(inline_closurecall.InlineWorker.inline_ir, "__wrapped__",
                           inline_closurecall.InlineWorker.inline_ir)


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


def _defined_in_eha(callee_ir: Any) -> bool:
    module = getattr(getattr(callee_ir.func_id, "func", None), "__module__", "") or ""
    return module == "eha" or module.startswith("eha.")


def _make_inline_ir(applies: Callable[[Any], bool]) -> Callable:
    def inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=None):
        if not applies(callee_ir):
            return _stock_inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=arg_typs)
        # numba compiles under its global compiler lock, so no other thread sees the swap
        inline_closurecall.copy = _OneMemo()
        try:
            return _stock_inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=arg_typs)
        finally:
            inline_closurecall.copy = copy

    inline_ir.__wrapped__ = _stock_inline_ir
    return inline_ir


def install(applies: Callable[[Any], bool] = _defined_in_eha) -> bool:
    """Route numba's inlining of the callees ``applies`` accepts (a callee's function IR ->
    bool; default: functions defined in ``eha``) through one shared copy memo. Returns whether
    it is installed: not with ``EHA_STOCK_INLINER=1``, nor where numba's inliner no longer
    copies through the ``copy`` module this replaces."""
    uninstall()
    if os.environ.get("EHA_STOCK_INLINER", "") not in ("", "0"):
        return False
    if getattr(inline_closurecall, "copy", None) is not copy:
        return False
    inline_closurecall.InlineWorker.inline_ir = _make_inline_ir(applies)
    return True


def uninstall() -> None:
    """numba's own inliner again."""
    inline_closurecall.InlineWorker.inline_ir = _stock_inline_ir
