"""eha._typing: numba's type inference with each signature resolved once gives the same code.

Each test compiles fresh kernels (new dispatchers, no cache) through numba's resolution and
through ours, and compares the LLVM IR, the results and how many resolutions ran.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from llvm_text import without_names
from numba.core.types import functions

from eha import _typing


def _make_kernel():
    @numba.njit(inline="always")
    def limited(x, lo, hi):
        return min(hi, max(lo, x))

    @numba.njit
    def kernel(x, out):
        # the same functions and operators on ints and on floats: a signature per pair of types
        acc = 0.0
        last = max(x.shape[0] - 1, 1)
        for i in range(x.shape[0]):
            a = limited(x[i] * 2.0, -1.0, 1.0) + math.exp(-abs(x[i]))
            b = limited(x[i] - 0.5, -2.0, 2.0) * math.exp(x[i] / 10.0)
            out[i] = a + b if a > b else a - b
            acc += out[i] * out[i] + abs(i - last) * (i + 1)
        return acc

    return kernel


class _CountResolutions:
    """How many times numba's own resolution ran."""

    def __enter__(self):
        self.count, self._stock = 0, _typing._stock_get_call_type

        def counting(*args):
            self.count += 1
            return self._stock(*args)

        _typing._stock_get_call_type = counting
        return self

    def __exit__(self, *exc):
        _typing._stock_get_call_type = self._stock


def _compile(ours: bool):
    """(LLVM IR, results, numba's own resolutions) of a fresh kernel."""
    if ours:
        assert _typing.install()
    else:  # numba's own path, through the name _CountResolutions counts
        _typing.uninstall()
        functions.BaseFunction.get_call_type = lambda *args: _typing._stock_get_call_type(*args)
    x = np.linspace(-3.0, 3.0, 7)
    try:
        kernel = _make_kernel()
        with _CountResolutions() as resolutions:
            out = np.empty_like(x)
            results = (kernel(x, out), out.tolist())
        (llvm,) = kernel.inspect_llvm().values()
    finally:
        _typing.install()
    return without_names(llvm), results, resolutions.count


def test_same_code_and_results_with_fewer_resolutions():
    stock_llvm, stock_results, stock_count = _compile(ours=False)
    ours_llvm, ours_results, ours_count = _compile(ours=True)
    assert ours_results == stock_results  # exactly
    assert ours_llvm == stock_llvm
    assert ours_count * 2 < stock_count, (ours_count, stock_count)


def test_a_failed_resolution_fails_again_with_numbas_message():
    def bad(x):
        return math.exp(x, x)

    for _ in range(2):  # a fresh dispatcher each time
        with pytest.raises(numba.core.errors.TypingError, match="exp"):
            numba.njit(bad)(1.0)


def test_installed_by_default_and_switched_off_by_the_environment(monkeypatch):
    assert functions.BaseFunction.get_call_type is _typing.get_call_type
    monkeypatch.setenv("EHA_STOCK_TYPING", "1")
    try:
        assert _typing.install() is False
        assert functions.BaseFunction.get_call_type is _typing._stock_get_call_type
        assert not _typing.resolved
    finally:
        monkeypatch.delenv("EHA_STOCK_TYPING")
        assert _typing.install() is True
