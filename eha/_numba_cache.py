"""Where numba caches the compiled kernels: a folder named after the sources' hash.

numba checks a cached function only against its own file's timestamp, so a kernel that calls
into another module would keep running stale code after that module changed (an upgrade, an
edit). Keying the cache folder on the content of every kernel source makes a change anywhere
compile afresh, while an unchanged install reuses its cache in every new process.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba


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
