"""The experiment pipeline: sweeps of tuning jobs, their results, tables, figures and recordings.

Importing it makes OmegaConf keep the parse trees of the interpolations it resolves
(:mod:`pipeline.parse_cache`): the same resolved values, parsed once per process.
"""

from .parse_cache import remember_parse_trees

remember_parse_trees()
