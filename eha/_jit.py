"""How eha compiles its kernels: numba options, and a cache folder named after the sources' hash.

numba checks a cached function only against its own file's timestamp, so a kernel that calls
into another module would keep running stale code after that module changed (an upgrade, an
edit). Keying the cache folder on the content of every kernel source makes a change anywhere
compile afresh, while an unchanged install reuses its cache in every new process.
"""

from __future__ import annotations

import hashlib
import os
import types
from functools import partial
from pathlib import Path

import numba

from . import _inlining, _liveness, _ssa, _typing


def configure() -> Path:
    """Point numba's cache at ``<base>/eha-numba-<hash>``; ``base`` is $NUMBA_CACHE_DIR if set,
    else the package's ``__pycache__``. Returns the folder."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(numba.__version__.encode())
    for source in sorted(here.glob("*.py")):  # every module a kernel may call into
        digest.update(source.name.encode())
        digest.update(source.read_bytes())
    base = Path(os.environ.get("NUMBA_CACHE_DIR") or here / "__pycache__")
    folder = base / f"eha-numba-{digest.hexdigest()[:16]}"
    numba.config.CACHE_DIR = str(folder)
    return folder


configure()  # before any kernel is defined
_inlining.install()
_ssa.install()
_liveness.install()
_typing.install()

# error_model="numpy": a division by zero gives inf or nan, which the integrator scores as a
# diverged run, instead of raising inside a batch; it also drops a zero check per division
# (about 10 % of a run's time). Inlining the integrator's helpers saves their calls (20 %).
kernel = partial(numba.njit, cache=True, error_model="numpy")


def kernel_variant(dispatcher, name: str, **constants):
    """A kernel of ``dispatcher``'s Python function with some of its module globals replaced
    (by name), cached under ``name``: numba prunes the branches a constant global decides
    before typing, so each variant compiles only its own code paths."""
    function = getattr(dispatcher, "py_func", dispatcher)  # NUMBA_DISABLE_JIT: the function itself
    clone = types.FunctionType(function.__code__, dict(function.__globals__, **constants), name,
                               function.__defaults__, function.__closure__)
    clone.__qualname__, clone.__doc__, clone.__module__ = name, function.__doc__, function.__module__
    return kernel(clone)
