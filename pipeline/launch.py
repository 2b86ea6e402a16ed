"""Starting a sweep: the kernels compiled once, and Hydra's basic sweeper told what the
pipeline's planner already knows.

:func:`compile_kernels` compiles (or loads) the simulator's kernels in the launching process
before any worker starts, so that the workers load numba's cache instead of all compiling the
same kernels at once on a fresh install. :func:`clean_stale` removes what killed writes left
in the jobs' folders that no job of the launch will clean up.

Before a sweep starts, :func:`pipeline.sweep.plan` has composed and validated every job and
found which are up to date. Hydra's basic sweeper would then compose every job once more, one
after the other in the launching process, before the first one starts
(``validate_batch_is_legal``: about 0.17 s a job, 26 s of idle workers for the paper's
150-job grid), and hand the up-to-date jobs to the workers too, each of which composes its
config again only to find its result there. :func:`planned_sweep` skips both for the duration of
a launch: the batch holds the plan's pending jobs only, and is not composed again in this
process. A batch entry the plan does not know is launched as before (the job itself checks
whether it is up to date).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence


from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.plugins import Plugins

from .sweep import Plan

_BASIC_SWEEPER = f"{BasicSweeper.__module__}.{BasicSweeper.__name__}"


def _hydras_basic_sweeper() -> type[BasicSweeper]:
    # Hydra's plugin scan loads its plugin modules afresh: the class it instantiates is the
    # one in its registry, not necessarily the one imported above
    return Plugins.instance().class_name_to_class.get(_BASIC_SWEEPER, BasicSweeper)


def compile_kernels(plan: Plan) -> None:
    """Compile the kernels the plan's pending jobs run (continuous and/or sampled-data
    control), or load them from the cache; nothing when every job is up to date."""
    from eha.simulator import compile_kernels as compile_eha

    kinds = {job.config.get("controller", {}).get("sample_time") is not None
             for job in plan.jobs if not job.up_to_date}
    for sampled in sorted(kinds):
        compile_eha(sampled=sampled)
    if kinds:
        from .recording import compile_thinning

        compile_thinning()


def clean_stale(plan: Plan, *, up_to_date_only: bool, wait: float = 0.0) -> None:
    """Remove the stale temporary files of a killed write from the folders of the plan's jobs.

    Before a launch, only the up-to-date jobs' folders need it (``up_to_date_only``): they are
    not launched, and a launched job removes its own. After a launch that was stopped (a full
    disk, Ctrl-C), every job's: a job killed mid-write with the sweep leaves its temporary files
    behind. A folder is cleaned under its job lock; one whose lock is still held after
    ``wait`` seconds in all (a killed job's child not yet gone) is left alone.
    """
    from .job import clean_stale_temps
    from .locks import FolderBusy, FolderLock

    deadline = time.monotonic() + wait
    for job in plan.jobs:
        if (job.up_to_date or not up_to_date_only) and any(job.job_dir.glob(".*.tmp")):
            try:
                with FolderLock(job.job_dir, "job", wait=max(0.0, deadline - time.monotonic())):
                    clean_stale_temps(job.job_dir)
            except (FolderBusy, OSError):
                continue


@contextlib.contextmanager
def planned_sweep(plan: Plan) -> Iterator[None]:
    """Within the block, Hydra's :class:`BasicSweeper` launches only ``plan``'s pending jobs
    and does not compose their configs a second time in this process."""
    up_to_date = {tuple(job.overrides) for job in plan.jobs if job.up_to_date}
    sweeper = _hydras_basic_sweeper()
    get_job_batch, validate = sweeper.get_job_batch, sweeper.validate_batch_is_legal

    def pending_batch(self: BasicSweeper) -> Sequence[Sequence[str]]:
        return [overrides for overrides in get_job_batch(self) if tuple(overrides) not in up_to_date]

    def validated_by_the_plan(self: BasicSweeper, batch: Sequence[Sequence[str]]) -> None:
        return None

    sweeper.get_job_batch = pending_batch
    sweeper.validate_batch_is_legal = validated_by_the_plan
    try:
        yield
    finally:
        sweeper.get_job_batch, sweeper.validate_batch_is_legal = get_job_batch, validate
