"""Run a job's work in a forked child, so that a signal takes down that job and nothing else.

A sweep's worker processes are long-lived (joblib's loky pool): if the out-of-memory killer,
a ``kill -9`` or a crash in compiled code ends one of them, loky tears the whole pool down
and every job in flight is lost with it. Running each job in a child forked from the warm
worker (the imports and compiled kernels are shared copy-on-write) keeps the worker alive: it
sees the child's exit status, records the job as failed with the signal, and goes on to the
next job. :func:`run_forked` forks a child for one work; :func:`run_reused` keeps the child
for the next works (what the libraries set up on first use is then set up once, not in every
job), and replaces it when it is gone or a work failed.

The child reports to the parent over a pipe (one JSON object per line), so what a killed job
had done (evaluations, history so far) is known without writing to disk. A reused child puts
its progress (the messages of kind ``progress``, each of which says all that was done so far)
into memory it shares with the parent instead (:class:`_ProgressSlot`): a line on the pipe woke
the parent at every optimiser iteration, 0.1 ms of a job's time each. A child ends when its
parent ends (``PR_SET_PDEATHSIG`` where Linux offers it, and a watchdog thread).
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import mmap
import os
import pickle
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NoReturn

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


def _status_of(run: Callable[[], int]) -> int:
    """The status ``run()`` returns, or 1 with its traceback printed if it raises; stdout and
    stderr flushed either way (a forked child ends with ``os._exit``, which does not)."""
    status = 1
    try:
        status = int(run())
    except BaseException:  # noqa: BLE001 - whatever it is, it ends the work with status 1
        import traceback

        traceback.print_exc()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
    return status


def _exit_with(child: Callable[[], int]) -> NoReturn:
    """End a forked child with :func:`_status_of` ``child``: it must never return into the
    parent's code."""
    status = 1
    try:
        status = _status_of(child)
    finally:
        os._exit(status)


#: The kind of message of which only the last counts: a child's progress so far.
PROGRESS = "progress"


class _ProgressSlot:
    """The last ``progress`` message of a reused child's work, in memory the child shares with
    its parent: the child writes each one there (no system call, no parent to wake), and the
    parent reads the last one once the work has ended, or the child with it.

    Two halves, each message into the one the header does not name, and then the header
    (its half and length, one 8-byte word) to it: a child killed while it writes leaves the
    header on the message before, whole. A message too large for a half goes on the pipe.
    """

    HALF = 1 << 20  # bytes: a history of about 40,000 iterations

    def __init__(self) -> None:
        self._memory = mmap.mmap(-1, 8 + 2 * self.HALF)  # anonymous and shared with a fork

    def clear(self) -> None:
        struct.pack_into("<Q", self._memory, 0, 0)

    def put(self, message: dict[str, Any]) -> bool:
        """Write ``message`` as the last one; False if it does not fit."""
        data = json.dumps(message, allow_nan=False).encode()
        if len(data) > self.HALF:
            self.clear()  # the pipe has the newer one
            return False
        (header,) = struct.unpack_from("<Q", self._memory, 0)
        half = 1 - (header & 1) if header else 0
        start = 8 + half * self.HALF
        self._memory[start:start + len(data)] = data
        struct.pack_into("<Q", self._memory, 0, (len(data) << 1) | half)
        return True

    def last(self) -> dict[str, Any] | None:
        """The last message written since :meth:`clear`, if any."""
        (header,) = struct.unpack_from("<Q", self._memory, 0)
        if not header:
            return None
        start = 8 + (header & 1) * self.HALF
        try:
            return json.loads(self._memory[start:start + (header >> 1)])
        except ValueError:
            return None

    def close(self) -> None:
        with contextlib.suppress(BufferError):
            self._memory.close()


def _line_sender(fd: int) -> Callable[[dict[str, Any]], None]:
    """``send(message)``: one JSON object a line on the pipe ``fd``, each line written at once."""
    writer = os.fdopen(fd, "w", buffering=1, encoding="utf-8")

    def send(message: dict[str, Any]) -> None:
        writer.write(json.dumps(message, allow_nan=False) + "\n")

    return send


def _outcome(status: int, usage: Any, messages: list[dict[str, Any]]) -> ChildOutcome:
    """The outcome of a child reaped with ``os.wait4``'s ``status`` and ``usage``."""
    max_rss = int(usage.ru_maxrss) * 1024  # KiB on Linux
    if os.WIFSIGNALED(status):
        return ChildOutcome(None, os.WTERMSIG(status), messages, max_rss)
    return ChildOutcome(os.waitstatus_to_exitcode(status), None, messages, max_rss)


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
        def child() -> int:
            os.close(read_fd)
            _die_with_parent(parent)
            return work(_line_sender(write_fd))

        _exit_with(child)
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
    return _outcome(status, usage, messages)


#: The first line a reused child sends for a work (it has it, and runs it), and the last (its
#: status and the work's peak memory).
_START, _END = "__start_of_work__", "__end_of_work__"
#: Works a reused child runs before it is replaced (what a long run of jobs leaves in its heap
#: is dropped with it).
REUSE_LIMIT = 100


def _peak_memory_bytes() -> int:
    """This process's peak resident memory since the last :func:`_reset_peak_memory`, bytes."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def _reset_peak_memory() -> None:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")  # resets VmHWM (Linux 4.0+)
    except OSError:
        pass


class _ReusedChild:
    """A child forked once, running one work after another: each work gets the child's warm
    state (what the libraries set up on first use: Rerun's stream, pyarrow, the parquet
    writer, about 60 ms of a grid job in a fresh fork) and runs with the parent's environment
    and working directory of the moment. A work that ends with a non-zero status ends the
    child with it, as a forked child's exit would."""

    def __init__(self, generation: Any) -> None:
        self.generation, self.works, self.parent = generation, 0, os.getpid()
        self.progress = _ProgressSlot()
        request_r, request_w = os.pipe()
        response_r, response_w = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:  # the child
            def child() -> int:
                os.close(request_w)
                os.close(response_r)
                _die_with_parent(self.parent)
                return _serve(request_r, response_w, self.progress)

            _exit_with(child)
        os.close(request_r)
        os.close(response_w)
        self.requests = os.fdopen(request_w, "wb")
        self.responses = os.fdopen(response_r, "r", encoding="utf-8")

    def alive(self) -> bool:
        try:
            return os.waitpid(self.pid, os.WNOHANG) == (0, 0)
        except ChildProcessError:
            return False

    def close(self) -> None:
        """Let the child end (it exits once its requests end) and reap it."""
        for f in (self.requests, self.responses):
            with contextlib.suppress(OSError):
                f.close()
        _end(self.pid, first=None)
        self.progress.close()

    def messages_with_progress(self, messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """A work's ``messages`` from the pipe, and its last progress from the shared slot."""
        last = self.progress.last()
        return messages if last is None else [*messages, last]


def _serve(request_fd: int, response_fd: int, progress: _ProgressSlot) -> int:
    """The reused child's loop: run each work sent, until the parent closes the requests.
    Returns the exit status."""
    requests = os.fdopen(request_fd, "rb")
    line = _line_sender(response_fd)

    def send(message: dict[str, Any]) -> None:
        if message.get("kind") != PROGRESS or not progress.put(message):
            line(message)
    while True:
        try:
            header = requests.read(8)
            if len(header) < 8:
                return 0
            work, environ, cwd = pickle.loads(requests.read(int.from_bytes(header, "little")))
        except KeyboardInterrupt:  # a Ctrl-C between works: the sweep is stopping
            return EXIT_INTERRUPTED
        if os.environ != environ:
            os.environ.clear()
            os.environ.update(environ)
        if os.getcwd() != cwd:
            os.chdir(cwd)
        progress.clear()
        send({"kind": _START})
        _reset_peak_memory()
        status = _status_of(lambda: work(send))
        send({"kind": _END, "status": status, "peak_memory_bytes": _peak_memory_bytes()})
        if status != 0:
            return status


_reused: _ReusedChild | None = None


def _started_work(child: _ReusedChild | None, payload: bytes, generation: Any) -> _ReusedChild | None:
    """The child (``child``, or a new one) that has received ``payload`` and started it. A
    child that was gone before it could start the work (killed while it waited: it is the
    out-of-memory killer's preferred victim) is replaced, and the work sent again; None if
    the new one is gone too."""
    global _reused
    for _ in range(2):
        if child is None:
            child = _reused = _ReusedChild(generation)
        child.works += 1
        try:
            child.requests.write(len(payload).to_bytes(8, "little") + payload)
            child.requests.flush()
            line = child.responses.readline()
        except BrokenPipeError:
            line = ""
        if line and json.loads(line).get("kind") == _START:
            return child
        child.close()  # gone (or not a child of ours any more): reaped
        child = _reused = None
    return None


def run_reused(work: Callable[[Callable[[dict[str, Any]], None]], int],
               on_start: Callable[[int], None] | None = None, *, generation: Any = None) -> ChildOutcome:
    """:func:`run_forked`, in a child this process forked for an earlier work if it is still
    there and of the same ``generation`` (else in a new one, which stays for the next).

    ``work`` is pickled to the child (with pickle, or with cloudpickle where pickle cannot: a
    closure), and runs with this process's environment and working directory. The outcome is
    :func:`run_forked`'s: the work's exit status, or the signal that ended the child during it;
    ``max_rss_bytes`` is the child's peak memory during this work (over all its works, when a
    signal ended it).
    """
    global _reused
    from joblib.externals import cloudpickle

    request = (work, dict(os.environ), os.getcwd())
    try:
        payload = pickle.dumps(request, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, AttributeError, TypeError):
        payload = cloudpickle.dumps(request)
    child = _reused
    if child is not None and (child.parent != os.getpid() or child.generation != generation
                              or child.works >= REUSE_LIMIT or not child.alive()):
        if child.parent == os.getpid():
            child.close()
        child = _reused = None
    try:
        child = _started_work(child, payload, generation)
    except BaseException:
        if _reused is not None:
            _end(_reused.pid)
        _reused = None
        raise
    if child is None:  # a child that cannot start a work: a fresh fork for this one
        return run_forked(work, on_start=on_start)
    messages: list[dict[str, Any]] = []
    try:
        if on_start is not None:
            on_start(child.pid)
        for line in child.responses:
            try:
                message = json.loads(line)
            except ValueError:
                continue  # a line cut short by the child's death
            if message.get("kind") == _END:
                status = int(message["status"])
                messages = child.messages_with_progress(messages)
                if status != 0:  # the child ends with it
                    _reused = None
                    child.close()
                return ChildOutcome(status, None, messages, int(message["peak_memory_bytes"]))
            messages.append(message)
        _reused = None
        _, status, usage = os.wait4(child.pid, 0)
        messages = child.messages_with_progress(messages)
        child.progress.close()
    except BaseException:
        _reused = None
        _end(child.pid)
        raise
    return _outcome(status, usage, messages)


def run(work: Callable[[Callable[[dict[str, Any]], None]], int], *, isolate: bool,
        on_start: Callable[[int], None] | None = None, reuse: bool = False,
        generation: Any = None) -> ChildOutcome:
    """:func:`run_forked` when ``isolate`` (and fork exists; :func:`run_reused` when ``reuse``),
    else ``work`` in this process with its messages collected: the same outcome either way,
    without the protection."""
    if isolate and fork_available():
        if reuse:
            return run_reused(work, on_start=on_start, generation=generation)
        return run_forked(work, on_start=on_start)
    sent: list[dict[str, Any]] = []
    return ChildOutcome(work(sent.append), None, sent)


def _end(pid: int, first: int | None = signal.SIGTERM) -> None:
    """Stop a child and reap it: ``first`` (None: only wait for it to exit), then SIGKILL."""
    for sig, wait in ((first, 2.0), (signal.SIGKILL, 5.0)):
        try:
            if sig is not None:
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
