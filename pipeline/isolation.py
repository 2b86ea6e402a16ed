"""Run a job's work in a forked child, so that a signal takes down that job and nothing else.

A sweep's worker processes are long-lived (joblib's loky pool): if the out-of-memory killer,
a ``kill -9`` or a crash in compiled code ends one of them, loky tears the whole pool down
and every job in flight is lost with it. Forking the warm worker for each job (a few ms, the
imports and compiled kernels are shared copy-on-write) keeps the worker alive: it sees the
child's exit status, records the job as failed with the signal, and goes on to the next job.

The child reports progress to the parent over a pipe (one JSON object per line), so what a
killed job had done (evaluations, history so far) is known without writing to disk. A child
ends when its parent ends (``PR_SET_PDEATHSIG`` where Linux offers it, and a watchdog thread).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

#: Set by the launching process of a sweep to its pid, so its workers can end with it.
LAUNCHER_PID_ENV = "EHA_SWEEP_PID"
#: ... and to its host name: a job on another machine (a Ray node, a SLURM node) can neither
#: signal nor watch that pid.
LAUNCHER_HOST_ENV = "EHA_SWEEP_HOST"
#: Exit status of a child whose work was interrupted (Ctrl-C): nothing was recorded.
EXIT_INTERRUPTED = 130
#: Exit status of a child that could not write its results (no space, read-only, ...).
EXIT_STORAGE = 74  # EX_IOERR

_PR_SET_PDEATHSIG = 1
# A job is a better victim for the out-of-memory killer than the sweep that runs it.
_OOM_SCORE_ADJ = 500


@dataclass
class ChildOutcome:
    """How a forked child ended.

    Attributes
    ----------
    exit_code : int or None
        Its exit status, None when a signal ended it.
    signal : int or None
        The signal that ended it (9 for SIGKILL), None when it exited.
    messages : list of dict
        The messages it sent, in order.
    max_rss_bytes : int
        Its peak resident memory, bytes.
    """

    exit_code: int | None
    signal: int | None
    messages: list[dict[str, Any]] = field(default_factory=list)
    max_rss_bytes: int = 0

    @property
    def signal_name(self) -> str | None:
        if self.signal is None:
            return None
        try:
            return signal.Signals(self.signal).name
        except ValueError:
            return f"signal {self.signal}"

    def last(self, kind: str) -> dict[str, Any] | None:
        """The last message of ``kind``, if any."""
        return next((m for m in reversed(self.messages) if m.get("kind") == kind), None)


def launcher_is_local() -> bool:
    """Whether the sweep's launching process runs on this machine (its host is not recorded:
    yes, as before hosts were)."""
    host = os.environ.get(LAUNCHER_HOST_ENV)
    return not host or host == socket.gethostname()


def fork_available() -> bool:
    return hasattr(os, "fork") and sys.platform != "win32"


def _die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends: the kernel's death signal, and a watchdog thread
    for where the kernel has none (or the signal is lost to a thread exit)."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
        try:
            with open("/proc/self/oom_score_adj", "w") as f:
                f.write(str(_OOM_SCORE_ADJ))
        except OSError:
            pass
    watch_parent(parent)


def watch_parent(parent: int, interval: float = 0.5) -> threading.Thread:
    """Start a daemon thread that ends this process (and its own children's pipe readers)
    once its parent process ``parent`` is gone (re-parented), polling every ``interval`` s."""

    def watch() -> None:
        while True:
            time.sleep(interval)
            if os.getppid() != parent:
                os.kill(os.getpid(), signal.SIGKILL)

    thread = threading.Thread(target=watch, name="parent-watchdog", daemon=True)
    thread.start()
    return thread


def run_forked(work: Callable[[Callable[[dict[str, Any]], None]], int],
               on_start: Callable[[int], None] | None = None) -> ChildOutcome:
    """Run ``work(send)`` in a forked child and wait for it.

    Parameters
    ----------
    work
        Called in the child with ``send(message)``, which passes a JSON-serialisable dict to
        the parent; its return value is the child's exit status. An exception in ``work``
        is printed and ends the child with status 1.
    on_start
        Called in the parent with the child's pid once it runs.

    Returns
    -------
    ChildOutcome

    Notes
    -----
    A ``KeyboardInterrupt`` in the parent while it waits ends the child (SIGTERM, then
    SIGKILL after 2 s) before it propagates.
    """
    parent = os.getpid()
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        status = 1
        try:
            os.close(read_fd)
            _die_with_parent(parent)
            writer = os.fdopen(write_fd, "w", buffering=1, encoding="utf-8")

            def send(message: dict[str, Any]) -> None:
                writer.write(json.dumps(message, allow_nan=False) + "\n")

            status = int(work(send))
            writer.flush()
        except BaseException:  # noqa: BLE001 - the child must never return into the parent's code
            import traceback

            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(status)
    os.close(write_fd)
    messages: list[dict[str, Any]] = []
    try:
        if on_start is not None:
            on_start(pid)
        with os.fdopen(read_fd, "r", encoding="utf-8") as reader:
            for line in reader:
                try:
                    messages.append(json.loads(line))
                except ValueError:
                    pass  # a line cut short by the child's death
        _, status, usage = os.wait4(pid, 0)
    except BaseException:
        _end(pid)
        raise
    max_rss = int(usage.ru_maxrss) * 1024  # KiB on Linux
    if os.WIFSIGNALED(status):
        return ChildOutcome(None, os.WTERMSIG(status), messages, max_rss)
    return ChildOutcome(os.waitstatus_to_exitcode(status), None, messages, max_rss)


def run(work: Callable[[Callable[[dict[str, Any]], None]], int], *, isolate: bool,
        on_start: Callable[[int], None] | None = None) -> ChildOutcome:
    """:func:`run_forked` when ``isolate`` (and fork exists), else ``work`` in this process
    with its messages collected: the same outcome either way, without the protection."""
    if isolate and fork_available():
        return run_forked(work, on_start=on_start)
    sent: list[dict[str, Any]] = []
    return ChildOutcome(work(sent.append), None, sent)


def _end(pid: int) -> None:
    """Stop a child and reap it."""
    for sig, wait in ((signal.SIGTERM, 2.0), (signal.SIGKILL, 5.0)):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            try:
                done, _ = os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                return
            if done:
                return
            time.sleep(0.02)


def likely_cause(sig: int | None, max_rss_bytes: int) -> str:
    """A sentence on why a job process got ``sig``, for its failure record."""
    if sig == signal.SIGKILL:
        return (f"killed with SIGKILL at {max_rss_bytes / 2**20:.0f} MiB peak memory: most likely the "
                "out-of-memory killer (see `dmesg` or `journalctl -k`), or a `kill -9`")
    if sig in (signal.SIGSEGV, signal.SIGBUS, signal.SIGILL, signal.SIGFPE):
        return f"crashed with {signal.Signals(sig).name}: a fault in compiled code (numba, pyarrow or rerun)"
    if sig == signal.SIGTERM:
        return "terminated with SIGTERM: stopped by a user, a scheduler or a shutdown"
    return f"ended by {signal.Signals(sig).name if sig else 'an unknown signal'}"
