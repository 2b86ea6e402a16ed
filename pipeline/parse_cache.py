"""OmegaConf's parse trees of interpolations, kept for the strings a process resolves again.

OmegaConf parses an interpolated string (``outputs/${name}``) with its ANTLR grammar every
time it resolves it: about 0.6 ms a string. A sweep resolves the same few strings for every
job (the job folder's ``hydra.sweep.subdir``, the log file's name), in the planner and in
each worker: 357 parses of 2.6 s planning the paper's grid, three or four a job in a worker.
A parse tree depends on the string alone and is only read once made (OmegaConf's visitor
walks it; each token keeps the text of the input it was read from), so the trees of the
strings seen last are kept and handed out again. A string that does not parse still raises
each time (errors are not kept).
"""

from __future__ import annotations

import functools

import omegaconf.base

#: How many strings' parse trees a process keeps (a sweep's configs have a few dozen).
KEPT = 512


def remember_parse_trees() -> None:
    """Make OmegaConf's resolution (``omegaconf.base``) reuse the parse tree of a string it
    parsed before; once per process, idempotent."""
    parse = omegaconf.base.parse
    if hasattr(parse, "cache_info"):  # kept already
        return
    omegaconf.base.parse = functools.lru_cache(maxsize=KEPT)(parse)
