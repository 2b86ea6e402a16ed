"""Atomic file writes: a reader never sees a half-written result, table or recording.

A write that fails (no space, read-only, a quota) raises, removes its temporary file and
leaves the target as it was; the data reaches the disk (``fsync``) before the rename, so a
crash cannot leave an empty file in place of a good one either.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import errno
import json
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _current_umask()


def clean_stale_temps(job_dir: Path) -> list[Path]:
    """Remove the ``.<name>.*.tmp`` files that :func:`atomic_path` leaves behind
    when a job is killed mid-write; returns what was removed."""
    removed = []
    for path in sorted(job_dir.glob(".*.tmp")):
        if path.is_file():
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, finish: Finisher | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    The temporary file lives in the same folder so that the final ``os.replace`` is an
    atomic rename on POSIX file systems. On an exception the temporary file is removed and
    ``path`` is left as it was. With ``finish``, the last steps (``fsync``, rename) run in its
    thread instead, after the block: ``path`` is in place once :meth:`Finisher.wait` returns.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if finish is None:
        _move_into_place(tmp, target)
    else:
        finish.submit(_move_into_place, tmp, target)


def _move_into_place(tmp: Path, target: Path) -> None:
    """``tmp`` onto ``target``: on the disk first, with the permissions a plain open() gives;
    ``tmp`` removed if that fails."""
    try:
        _fsync(tmp)
        # mkstemp creates 0600 files; give the result the permissions a plain open() would
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


class Finisher:
    """The last steps of a job's atomic writes (:func:`atomic_path`'s ``fsync`` and rename),
    done one after the other in a thread of their own while the job goes on.

    An ``fsync`` waits for the disk (0.8 ms a file here, 0.1 ms of it on the processor): the
    job's artefacts reach it while the job scores its result, instead of before. Call
    :meth:`wait` before anything that needs the files in place (their checksums, the result
    that names them); it raises the first error of those steps.
    """

    def __init__(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="finish-writes")
        self._pending: list[concurrent.futures.Future[None]] = []

    def submit(self, step: Callable[..., None], *args: Any) -> None:
        self._pending.append(self._pool.submit(step, *args))

    def wait(self) -> None:
        """Wait for every step submitted so far; raise the first one's error, if any."""
        pending, self._pending = self._pending, []
        errors = [exc for future in pending if (exc := future.exception()) is not None]
        if errors:
            raise errors[0]

    def __enter__(self) -> Finisher:
        return self

    def __exit__(self, *exc_info: Any) -> None:
        """Wait for the steps (their errors are the caller's only through :meth:`wait`) and end
        the thread."""
        self._pool.shutdown(wait=True)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def atomic_write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON to ``path`` atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=True) + "\n")


#: errno values that mean "this folder cannot take more data": every later write fails alike.
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                            errno.EFBIG, errno.EIO})


class StorageError(RuntimeError):
    """Results cannot be written where they belong (no space, read-only, no permission)."""


def is_storage_error(exc: BaseException) -> bool:
    """True for a :class:`StorageError` or an OSError of :data:`STORAGE_ERRNOS`, also when
    it is the cause of another exception (pyarrow and rerun wrap them)."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, StorageError) or (isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS):
            return True
        if isinstance(exc, OSError) and exc.errno is None and "No space left" in str(exc):
            return True  # pyarrow's IO errors carry the message, not the errno
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


def storage_message(exc: BaseException, where: str | os.PathLike[str]) -> str:
    """One line for a storage failure: what failed where, and the way out."""
    if isinstance(exc, StorageError):
        return str(exc)
    reason = getattr(exc, "strerror", None) or str(exc)
    name = getattr(exc, "filename", None) or where
    hint = {errno.ENOSPC: "free some space", errno.EDQUOT: "free some space (quota)",
            errno.EROFS: "the file system is read-only", errno.EACCES: "check the folder's permissions",
            errno.EPERM: "check the folder's permissions"}.get(getattr(exc, "errno", None), "check the disk")
    return f"cannot write {name}: {reason}; {hint}, then rerun the same command to resume"
