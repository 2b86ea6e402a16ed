"""Compile time: numba's SSA reconstruction, made to visit only the blocks a variable is in.

numba's ``reconstruct_ssa`` fixes one variable at a time (every variable assigned more than
once, or used where its one assignment does not dominate), and for each of them rewrites every
block of the function twice: once to give its assignments fresh names, once to point its uses
at the reaching assignment, inserting phi nodes. The cost grows with variables x statements.
The integrator's kernel, with its closed loop inlined at five sites, has thousands of both: it
spent 7.9 of its 29.5 s of compile in that pass (numba 0.68).

A block that neither assigns nor reads the variable comes out of both rewrites with the same
statements, in the same order; only the blocks where a phi node is placed change besides. So
:func:`install` gives numba a ``_run_ssa`` that indexes once which blocks name each variable and
runs numba's own two rewrites (its handlers, its phi placement, its ``scope.redefine`` in the
same order) on those blocks only, keeping the others' block objects. The IR is the same, name
for name (``tests/eha/test_ssa.py``), and so is the integrator's LLVM IR (``tests/eha/test_jit.py``);
``tests/eha/test_pinned.py`` holds the kernels' results to the last bit. ``EHA_STOCK_SSA=1``
switches it off (``benchmarks/bench_compile.py`` times both ways).
"""

from __future__ import annotations

import os
from collections import defaultdict

from numba.core import errors, ir, ssa
from numba.core.analysis import compute_cfg_from_blocks

# the unwrapped function also when this module is imported again
_stock_run_ssa = getattr(ssa._run_ssa, "__wrapped__", ssa._run_ssa)


def _blocks_naming(blocks: dict[int, ir.Block]) -> dict[str, list[int]]:
    """Each variable name -> the labels of the blocks with a statement that assigns or reads
    it, in the blocks' order."""
    where: dict[str, list[int]] = defaultdict(list)
    for label, block in blocks.items():
        for name in {var.name for stmt in block.body for var in stmt.list_vars()}:
            where[name].append(label)
    return where


def _run_ssa(blocks: dict[int, ir.Block]) -> dict[int, ir.Block]:
    """numba's ``ssa._run_ssa``, rewriting only the blocks each violating variable is in."""
    if not blocks:
        return {}
    cfg = compute_cfg_from_blocks(blocks)
    df_plus = ssa._iterated_domfronts(cfg)
    violators = ssa._find_defs_violators(blocks, cfg)
    cache_list_vars = ssa._CacheListVars()
    scope = ssa._get_scope(blocks)  # the first block's, as numba's rewrites take it
    where = _blocks_naming(blocks)
    blocks = dict(blocks)
    for varname in violators:
        # Fixing one variable renames only its own assignments and uses, and its phi nodes
        # name only its versions: every other variable stays in the blocks indexed above.
        labels = where[varname]
        states = dict(scope=scope, varname=varname, defmap=defaultdict(list))
        fresh = ssa._run_block_rewrite({label: blocks[label] for label in labels}, states,
                                       ssa._FreshVarHandler())
        defmap = states["defmap"]
        states = dict(scope=scope, varname=varname, defmap=defmap, phimap=defaultdict(list), cfg=cfg,
                      phi_locations=ssa._compute_phi_locations(df_plus, defmap))
        fixed = ssa._run_block_rewrite(fresh, states, ssa._FixSSAVars(cache_list_vars))
        blocks.update(fixed)
        for label, phis in states["phimap"].items():
            if label in fixed:
                fixed[label].body = phis + fixed[label].body
            else:  # a phi in a block that does not name the variable: a new block, as numba's
                old = blocks[label]
                blocks[label] = ir.Block(scope=old.scope, loc=old.loc)
                blocks[label].body = phis + old.body
    if compute_cfg_from_blocks(blocks) != cfg:
        raise errors.CompilerError("CFG mutated in SSA pass")
    return blocks


_run_ssa.__wrapped__ = _stock_run_ssa  # type: ignore[attr-defined]


#: The parts of numba's SSA module :func:`_run_ssa` runs (numba 0.68's)
_NUMBAS_OWN = ("_iterated_domfronts", "_find_defs_violators", "_CacheListVars", "_get_scope",
               "_run_block_rewrite", "_FreshVarHandler", "_FixSSAVars", "_compute_phi_locations")


def install() -> bool:
    """Use :func:`_run_ssa` for every SSA reconstruction in this process; returns whether it
    is installed: not with ``EHA_STOCK_SSA=1``, nor with a numba whose SSA module lacks a part
    it runs."""
    uninstall()
    if os.environ.get("EHA_STOCK_SSA", "") not in ("", "0"):
        return False
    if not all(hasattr(ssa, name) for name in _NUMBAS_OWN):  # another numba's SSA: its own path
        return False
    ssa._run_ssa = _run_ssa
    return True


def uninstall() -> None:
    """numba's own SSA reconstruction again."""
    ssa._run_ssa = _stock_run_ssa
