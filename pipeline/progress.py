"""A sweep's progress on the console: one live bar on a terminal, a few plain lines elsewhere.

The launching process polls the planned job folders (any launcher: joblib, basic, submitit)
and shows jobs done of the total, failed jobs, the rate, the elapsed time and an estimate of
the time left. On a terminal that is a tqdm bar redrawn in place; on anything else (CI, DVC,
a pipe or a file) a ``sweep progress: ...`` line each time another 10 % of the jobs is done,
and in between at most every 10 s (less often as a long sweep goes on), so that a sweep of
150 jobs prints a few dozen lines.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TextIO

from . import limits
from .results import load_result
from .sweep import Plan

PLAIN_INTERVAL = 10.0  # s: the most often a plain progress line is printed between 10 % steps
PLAIN_INTERVAL_SHARE = 0.05  # ... and then at most every 5 % of the elapsed time (long sweeps)
STEPS = 10  # a plain line at each tenth of the jobs


def _job_state(job_dir: Path, digest: str, up_to_date: bool, since: float) -> str:
    """'ok', 'failed', or 'pending' of one job of a sweep that started at ``since`` (epoch s).

    A job to (re)compute is done once it wrote a result of its config hash after ``since``;
    an up-to-date job is done from the start.
    """
    path = Path(job_dir) / "result.json"
    result = load_result(path)
    if result is None or result.get("config_hash") != digest:
        return "pending"
    if not up_to_date:
        try:
            if path.stat().st_mtime < since - 1.0:
                return "pending"
        except OSError:
            return "pending"
    return "ok" if result.get("status") == "ok" else "failed"


def count_done(jobs: list[tuple[Path, str, bool]], since: float,
               states: list[str] | None = None) -> tuple[int, int]:
    """(finished jobs, of which failed) among ``(job_dir, config_hash, up_to_date)`` triples.

    ``states``, when given, carries each job's state from one call to the next: a finished
    job is not read again (a 1500-job sweep would otherwise parse 1500 results a second).
    """
    if states is None:
        states = ["pending"] * len(jobs)
    for i, (d, h, u) in enumerate(jobs):
        if states[i] == "pending":
            states[i] = _job_state(d, h, u, since)
    return sum(s != "pending" for s in states), states.count("failed")


def format_duration(seconds: float) -> str:
    """``9.3 s``, ``4m05s``, ``2h07m``."""
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(int(round(seconds)), 60)
    if minutes < 60:
        return f"{minutes}m{secs:02d}s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m"


def format_progress(done: int, failed: int, total: int, elapsed: float, computed: int | None = None) -> str:
    """``sweep progress: k/N jobs done (f failed), rate, elapsed ..., ETA ...``.

    ``computed`` is how many of the ``done`` jobs were computed in ``elapsed`` (the others were
    up to date); with it, the line has the rate and, until the sweep is done, the ETA.
    """
    tail = f" ({failed} failed)" if failed else ""
    line = f"sweep progress: {done}/{total} jobs done{tail}"
    if computed is None:
        return f"{line}, elapsed {elapsed:.1f} s"
    if computed > 0 and elapsed > 0:
        rate = computed / elapsed
        line += f", {rate:.2f} jobs/s" if rate >= 1 else f", {1 / rate:.1f} s/job"
    line += f", elapsed {format_duration(elapsed)}"
    if done < total:
        line += f", ETA {format_duration((total - done) * elapsed / computed)}" if computed > 0 else ", ETA unknown"
    return line


def _is_terminal(stream: TextIO) -> bool:
    """A terminal a bar can be drawn on (a pseudo-terminal of width 0 gets plain lines)."""
    try:
        return (stream.isatty() and os.environ.get("TERM", "") != "dumb"
                and os.get_terminal_size(stream.fileno()).columns > 0)
    except (AttributeError, ValueError, OSError):
        return False


class ProgressMonitor:
    """Show the sweep's progress while it runs, whatever the launcher; stop it on a full disk.

    Polls the planned job folders from a daemon thread of the launching process, so progress
    shows with the basic, joblib and submitit launchers alike (the jobs' own logs may live
    elsewhere, e.g. in ``.submitit/`` folders). ``bar``: a tqdm bar (default: when ``stream`` is
    a terminal) or plain lines.
    """

    def __init__(self, p: Plan, stream: TextIO | None = None, interval: float = 1.0,
                 bar: bool | None = None) -> None:
        self._jobs = [(job.job_dir, job.config_hash, job.up_to_date) for job in p.jobs]
        self._root, self._disk_bytes = p.root, p.disk_bytes
        self.stop_reason: str | None = None
        self._stream = stream if stream is not None else sys.stderr
        self._use_bar = _is_terminal(self._stream) if bar is None else bar
        self._bar = None
        self._interval = interval
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="sweep-progress", daemon=True)
        self._started = time.perf_counter()
        self._since = time.time()
        self._last: tuple[int, int] | None = None  # the latest (done, failed)
        self._first = 0  # jobs done when the sweep started (up to date)
        self._printed: tuple[int, int] | None = None  # the last plain line's (done, failed)
        self._printed_at = 0.0

    def __enter__(self) -> "ProgressMonitor":
        self._started = time.perf_counter()
        self._since = time.time()
        self._states = ["pending"] * len(self._jobs)
        self._last = self._printed = count_done(self._jobs, self._since, self._states)
        self._first = self._last[0]
        self._printed_at = self._started
        if self._use_bar:
            self._open_bar()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            try:
                self._report(final=True)
            finally:
                if self._bar is not None:
                    self._bar.close()
                    self._bar = None

    def _open_bar(self) -> None:
        from tqdm import tqdm

        done, failed = self._last
        self._bar = tqdm(total=len(self._jobs), initial=done, desc="sweep", unit="job",
                         file=self._stream, dynamic_ncols=True, leave=True, smoothing=0.1,
                         mininterval=0.5)
        self._bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=True)

    def _report(self, final: bool = False) -> None:
        now = count_done(self._jobs, self._since, self._states)
        changed = now != self._last
        self._last = now
        if self._bar is not None:
            done, failed = now
            if changed:
                self._bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=False)
                self._bar.update(done - self._bar.n)
            self._bar.refresh()  # the elapsed time and ETA move on between jobs too
            return
        if now == self._printed:
            return
        elapsed = time.perf_counter() - self._started
        total = len(self._jobs)
        step = now[0] * STEPS // max(total, 1) > self._printed[0] * STEPS // max(total, 1)
        quiet_for = time.perf_counter() - self._printed_at
        if final or step or quiet_for >= max(PLAIN_INTERVAL, PLAIN_INTERVAL_SHARE * elapsed):
            self._printed, self._printed_at = now, time.perf_counter()
            print(format_progress(*now, total, elapsed, computed=now[0] - self._first),
                  file=self._stream, flush=True)

    def _check_space(self) -> None:
        """Stop the sweep (SIGUSR1 to this process) once the disk cannot take another job."""
        free = limits.free_disk(self._root)
        if self.stop_reason is None and free is not None and free < self._disk_bytes \
                and self._last is not None and self._last[0] < len(self._jobs):
            self.stop_reason = (f"only {free / 2**20:.1f} MiB free under {self._root}, and a job writes "
                                f"about {self._disk_bytes / 2**20:.1f} MiB")
            os.kill(os.getpid(), signal.SIGUSR1)

    def _run(self) -> None:
        first = True
        while first or not self._stop.wait(self._interval):
            try:
                if not first:
                    with self._lock:
                        self._report()
                self._check_space()
            except Exception:  # noqa: BLE001 - progress must never break a sweep
                pass
            first = False
