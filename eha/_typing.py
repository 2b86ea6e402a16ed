"""Compile time: numba's type inference, resolving each function signature once.

numba types every call and operator of a function by trying the templates registered for it
(``types.BaseFunction.get_call_type``), for every occurrence: the integrator's kernel, with its
closed loop inlined at five sites, asks about 9,000 times, for about 180 distinct signatures
(``+`` on two floats, ``math.exp`` of a float, an array's item, ...), and the templates' tries
were about 40 % of its type inference (5.3 of 8 s).

:func:`install` keeps the signature each (function type, typing context, argument types,
keyword types) resolved to, and hands it back when the same question comes again. Only
successful resolutions are kept (a failure raises again, with numba's message); a function
type that gains templates (an extension registered later) is a new type, so a new key. The
kernels' LLVM IR is the same (``tests/eha/test_typing.py``, ``tests/eha/test_jit.py``).
``EHA_STOCK_TYPING=1`` switches it off (``benchmarks/bench_compile.py`` times both ways).
"""

from __future__ import annotations

import os
from typing import Any

from numba.core.types import functions

_BaseFunction = functions.BaseFunction
# the unwrapped method also when this module is imported again
_stock_get_call_type = getattr(_BaseFunction.get_call_type, "__wrapped__", _BaseFunction.get_call_type)

#: (function type, typing context, argument types, keyword types) -> the signature numba resolved
resolved: dict[tuple, Any] = {}


def get_call_type(self, context, args, kws):
    """numba's ``BaseFunction.get_call_type``, once per distinct question."""
    key = (self, context, tuple(args), tuple(kws.items()))
    try:
        return resolved[key]
    except KeyError:
        pass
    except TypeError:  # an unhashable argument type: numba's own path
        return _stock_get_call_type(self, context, args, kws)
    signature = _stock_get_call_type(self, context, args, kws)
    if signature is not None:
        resolved[key] = signature
    return signature


get_call_type.__wrapped__ = _stock_get_call_type  # type: ignore[attr-defined]


def install() -> bool:
    """Resolve each signature once in this process; returns whether it is installed: not with
    ``EHA_STOCK_TYPING=1``."""
    uninstall()
    if os.environ.get("EHA_STOCK_TYPING", "") not in ("", "0"):
        return False
    _BaseFunction.get_call_type = get_call_type
    return True


def uninstall() -> None:
    """numba's own resolution again (and nothing kept)."""
    _BaseFunction.get_call_type = _stock_get_call_type
    resolved.clear()
