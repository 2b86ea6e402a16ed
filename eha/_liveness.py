"""Compile time: numba's liveness analysis, on bit sets instead of sets of names.

numba computes which variables are live at each block's entry (``analysis.compute_live_map``)
whenever a pass post-processes the IR: dozens of times per kernel. Its fixed point first
propagates, for every block, the set of every variable defined on some path into it, which
for a function of thousands of blocks and variables is thousands of unions of sets of
thousands of names per sweep: in the integrator's compile the analysis was about a fifth of
the time (7 of 57 s under a profiler).

:func:`install` gives numba the same fixed points, computed on Python integers with one bit
per variable, and converts the live sets back to sets of names at the end. The iteration is
numba's own, in the same order (each block's entry set only grows, so the same sweeps stop at
the same, least, fixed point); only the representation differs. The result is equal, set for
set (``tests/eha/test_liveness.py``), and so is the integrator's LLVM IR (``tests/eha/test_jit.py``). ``EHA_STOCK_LIVENESS=1``
switches it off (``benchmarks/bench_compile.py`` times both ways).
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Iterable

from numba.core import analysis, ir_utils

# the unwrapped function also when this module is imported again
_stock_compute_live_map = getattr(analysis.compute_live_map, "__wrapped__", analysis.compute_live_map)


def compute_live_map(cfg, blocks, var_use_map, var_def_map):
    """numba's ``analysis.compute_live_map``: the variables that must be alive at the entry of
    each block, {block label: set of names}, computed on bit sets."""
    bit: dict[str, int] = {}

    def bits(names: Iterable[str]) -> int:
        value = 0
        for name in names:
            value |= 1 << bit.setdefault(name, len(bit))
        return value

    uses = {label: bits(var_use_map[label]) for label in blocks}
    defs = defaultdict(int, {label: bits(var_def_map[label]) for label in blocks})
    topo_order = cfg.topo_order()

    def fixed_point(sweep, values: dict) -> None:
        old, new = None, tuple(values.values())
        while old != new:
            sweep(values)
            old, new = new, tuple(values.values())

    def def_reach(reach: defaultdict) -> None:
        for label in topo_order:
            reach[label] |= defs[label] | uses.get(label, 0)
            for successor, _ in cfg.successors(label):
                reach[successor] |= reach[label]

    def liveness(live: dict) -> None:
        for label in reversed(topo_order):
            for predecessor, _ in cfg.predecessors(label):
                live[predecessor] |= live[label] & def_reach_map[predecessor] & ~defs[predecessor]

    live_map = dict(uses)
    def_reach_map: defaultdict = defaultdict(int)
    fixed_point(def_reach, def_reach_map)
    fixed_point(liveness, live_map)
    names = list(bit)
    return {label: _names(value, names) for label, value in live_map.items()}


def _names(value: int, names: list[str]) -> set[str]:
    found = set()
    while value:
        low = value & -value
        found.add(names[low.bit_length() - 1])
        value ^= low
    return found


compute_live_map.__wrapped__ = _stock_compute_live_map  # type: ignore[attr-defined]


def install() -> bool:
    """Use :func:`compute_live_map` for every liveness analysis in this process; returns whether
    it is installed: not with ``EHA_STOCK_LIVENESS=1``."""
    uninstall()
    if os.environ.get("EHA_STOCK_LIVENESS", "") not in ("", "0"):
        return False
    analysis.compute_live_map = ir_utils.compute_live_map = compute_live_map
    return True


def uninstall() -> None:
    """numba's own liveness analysis again."""
    analysis.compute_live_map = ir_utils.compute_live_map = _stock_compute_live_map
