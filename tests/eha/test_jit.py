"""eha._jit: the kernels' compile, with eha's replacements of numba's passes installed.

The replacements' own tests (``test_inlining.py``, ``test_ssa.py``, ``test_liveness.py``,
``test_typing.py``)
compare them with numba's passes on small kernels and on the kernels' own code; this one
compiles the integrator's kernel both ways from an empty cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from eha import _inlining, _liveness, _ssa, _typing

_INTEGRATOR_IR = """
import hashlib
from llvm_text import without_names
from eha.simulator import compile_kernels
from eha.integrator import integrate_auto
compile_kernels(method="auto")
(llvm,) = integrate_auto.inspect_llvm().values()
print(hashlib.sha256(without_names(llvm).encode()).hexdigest())
"""


def test_every_replacement_is_installed_on_import():
    from numba.core import analysis, inline_closurecall, ir_utils, ssa
    from numba.core.types import functions

    assert inline_closurecall.InlineWorker.inline_ir is not _inlining._stock_inline_ir
    assert ssa._run_ssa is _ssa._run_ssa
    assert analysis.compute_live_map is ir_utils.compute_live_map is _liveness.compute_live_map
    assert functions.BaseFunction.get_call_type is _typing.get_call_type


@pytest.mark.slow
def test_the_integrators_kernel_compiles_to_the_same_llvm_ir(tmp_path):
    """integrate_auto from an empty cache through numba's SSA reconstruction, liveness analysis
    and signature resolution and through ours (about 30 s each). (numba's inliner numbers some
    values differently in the LLVM IR; ``bench_compile.py`` compares the assembly with it.)"""
    digests = []
    for stock in ("1", "0"):
        env = dict(os.environ, EHA_STOCK_SSA=stock, EHA_STOCK_LIVENESS=stock, EHA_STOCK_TYPING=stock,
                   NUMBA_CACHE_DIR=str(tmp_path / stock),
                   PYTHONPATH=os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
        digests.append(subprocess.run([sys.executable, "-c", _INTEGRATOR_IR], env=env, check=True,
                                      capture_output=True, text=True).stdout.strip())
    assert digests[0] == digests[1]
