"""``python -m pipeline record DIR``: one Rerun recording of a sweep, ``DIR/sweep.rrd``.

Each job's ``recording.rrd`` goes in as a recording of its own, with its recording id and the
project's application id (:data:`pipeline.recording.APPLICATION_ID`), named after its job
folder, behind one blueprint: opened with ``rerun DIR/sweep.rrd``, the viewer holds every job
in one session, and stepping from one recording to the next (the recordings panel, or
Ctrl+Shift+]) keeps the layout, the tab and the time cursor, so the jobs compare side by side.
One blueprint serves every job: its gain planes are unit squares whatever a job's search box
(each recording draws its own ticks), and every controller tunes c1, c2, Q and K.

The jobs are those the sweep's manifest (``DIR/sweep.json``, written by ``python -m pipeline
run -m``) lists, else every folder under ``DIR`` with a ``result.json``; a job without a
complete recording (a failed or unfinished one) is left out, with a warning. The file is
written whole or not at all: the per-job copies and the merge (``rerun rrd merge``, the CLI
rerun-sdk installs) go to temporary files, checked (a footer, one recording per job) before
the result is renamed onto ``sweep.rrd``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import warnings
from collections.abc import Sequence
from pathlib import Path

from .io import atomic_path
from .recording import (APPLICATION_ID, RecordingError, _footer_problem, _require_complete, default_blueprint,
                        rerun_executable)

#: The sweep's manifest (``pipeline.sweep.MANIFEST_FILE``; not imported: it pulls in Hydra).
MANIFEST_FILE = "sweep.json"
SWEEP_RECORDING = "sweep.rrd"
#: Seconds ``rerun rrd merge`` may take (about 0.1 s a job).
MERGE_TIMEOUT_S = 3600.0


class SweepRecordError(RuntimeError):
    """No sweep recording can be written: a missing folder, no jobs, a failed merge."""


def sweep_jobs(folder: str | Path) -> list[Path]:
    """The job folders of the sweep in ``folder``: those its ``sweep.json`` lists, or (without
    a readable one) every folder under it with a ``result.json``; sorted.

    Raises
    ------
    SweepRecordError
        When ``folder`` is not a folder.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise SweepRecordError(f"no such folder: {folder}")
    try:
        listed = json.loads((folder / MANIFEST_FILE).read_text(encoding="utf-8"))["jobs"]
    except (OSError, ValueError, KeyError, TypeError):
        listed = None
    if isinstance(listed, dict):
        return sorted(folder / str(rel) for rel in listed)
    return sorted(path.parent for path in folder.rglob("result.json"))


def _recording_name(folder: Path, job: Path) -> str:
    """A job's recording name: its folder, relative to the sweep's when it is under it."""
    try:
        return str(job.relative_to(folder))
    except ValueError:
        return job.name


def _named_copy(source: Path, target: Path, name: str) -> str:
    """Copy the recording of ``source`` (its data, not its blueprint) to ``target``, named
    ``name``; return its recording id.

    Raises
    ------
    RecordingError
        When ``source`` is not a complete recording of this project.
    """
    import rerun as rr
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(_require_complete(source))
        stores = reader.recordings()
    if len(stores) != 1 or stores[0].application_id != APPLICATION_ID:
        found = ", ".join(f"{s.application_id}/{s.recording_id}" for s in stores) or "none"
        raise RecordingError(f"{source} is not one recording of {APPLICATION_ID} (it holds: {found})")
    store = stores[0]
    # send_properties=False: the job's own start time and properties come with its chunks.
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=store.recording_id, send_properties=False)
    try:
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        rec.save(target)
        rr.send_chunks(reader.stream(store=store).drop(components=["RecordingInfo:name"]), recording=rec)
        rec.send_recording_name(name)
        rec.flush(timeout_sec=60.0)
    finally:
        rec.disconnect()
    return store.recording_id


def _blueprint_for(job: Path):
    """The job layout, for the gains and valve limit of ``job``'s result (the defaults of
    this project when it does not read)."""
    try:
        result = json.loads((job / "result.json").read_text(encoding="utf-8"))
        gains = [str(g) for g in result["gain_names"]]
        u_max = ((result.get("config") or {}).get("plant") or {}).get("u_max")
    except (OSError, ValueError, KeyError, TypeError):
        gains, u_max = ["c1", "c2", "Q", "K"], None
    return default_blueprint(gains, u_max=float(u_max) if isinstance(u_max, (int, float)) else None)


def write_sweep_recording(folder: str | Path, out: str | Path | None = None, *,
                          warn=None) -> tuple[Path, list[str]]:
    """Write the sweep recording of ``folder`` (see the module's docstring).

    Parameters
    ----------
    folder : str or os.PathLike
        The sweep folder (``outputs/<name>``).
    out : str or os.PathLike, optional
        Where to write it (default ``folder/sweep.rrd``).
    warn : callable, optional
        Called with a message for each job left out (default: print to stderr).

    Returns
    -------
    (pathlib.Path, list of str)
        The file written and the names of its recordings (one per job, in the file's order).

    Raises
    ------
    SweepRecordError
        When ``folder`` is missing, holds no job with a complete recording, or the merge
        fails; nothing is written then.
    OSError
        When the file cannot be written (nothing is left half-written).
    """
    from rerun.chunk import RrdReader

    folder = Path(folder)
    out = Path(out) if out is not None else folder / SWEEP_RECORDING
    warn = warn or (lambda message: print(f"warning: record: {message}", file=sys.stderr))
    jobs = sweep_jobs(folder)
    if not jobs:
        raise SweepRecordError(f"no jobs in {folder}: no {MANIFEST_FILE} and no folder with a result.json")
    work = Path(tempfile.mkdtemp(prefix="sweep-record-"))
    try:
        copies, names, ids = [], [], []
        for job in jobs:
            name = _recording_name(folder, job)
            copy = work / f"{len(copies):05d}.rrd"
            try:
                rid = _named_copy(job / "recording.rrd", copy, name)
            except (OSError, RecordingError) as exc:
                warn(f"{job} left out: {exc}")
                continue
            if rid in ids:  # a copied job folder: the viewer would merge the two into one
                warn(f"{job} left out: the same recording ({rid}) as {names[ids.index(rid)]}")
                continue
            ids.append(rid)
            copies.append(copy)
            names.append(name)
        if not copies:
            raise SweepRecordError(f"none of the {len(jobs)} jobs of {folder} has a complete recording.rrd")
        layout = work / "blueprint.rbl"
        _blueprint_for(jobs[0]).save(APPLICATION_ID, layout)
        with atomic_path(out) as tmp:
            merged = work / "sweep.rrd"
            try:
                done = subprocess.run([rerun_executable(), "rrd", "merge", "-o", str(merged), str(layout),
                                       *map(str, copies)], capture_output=True, text=True,
                                      timeout=MERGE_TIMEOUT_S, check=False)
            except (OSError, subprocess.TimeoutExpired) as exc:
                raise SweepRecordError(f"rerun rrd merge did not run: {exc}") from exc
            if done.returncode != 0:
                raise SweepRecordError(f"rerun rrd merge failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
            if (problem := _footer_problem(merged)) is not None:
                raise SweepRecordError(f"rerun rrd merge wrote an incomplete file ({problem})")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                stores = RrdReader(merged).recordings()
            if sorted(s.recording_id for s in stores) != sorted(ids) or {s.application_id for s in stores} != {APPLICATION_ID}:
                raise SweepRecordError(f"the merged file holds {len(stores)} recordings, not the {len(ids)} jobs")
            shutil.copyfile(merged, tmp)
        by_id = dict(zip(ids, names))
        return out, [by_id[s.recording_id] for s in stores]
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv: Sequence[str], prog: str = "python -m pipeline record") -> int:
    """The ``record`` command; returns its exit status (2: bad input, 1: a write failed)."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Put every job of a sweep in one Rerun recording, DIR/sweep.rrd: one recording "
                               "per job (named after its folder, the project's application id) behind the job "
                               "layout, so the viewer opens them together (rerun DIR/sweep.rrd) and steps "
                               "between them. The jobs: those DIR/sweep.json lists, else every folder with a "
                               "result.json.")
    parser.add_argument("dir", type=Path, metavar="DIR", help="the sweep folder, e.g. outputs/table2")
    parser.add_argument("--out", type=Path, default=None, metavar="FILE",
                        help=f"where to write it (default: DIR/{SWEEP_RECORDING})")
    try:
        ns = parser.parse_args(list(argv))
    except SystemExit as exc:  # --help (0) or a usage error (2): a status, not an exception
        return int(exc.code or 0)
    try:
        out, names = write_sweep_recording(ns.dir, ns.out)
    except SweepRecordError as exc:
        print(f"error: record: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: record: cannot write {ns.out or ns.dir / SWEEP_RECORDING}: {exc.strerror or exc}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("\ninterrupted: record wrote nothing", file=sys.stderr)
        return 130
    print(f"{out}: {len(names)} recordings, one per job; open with: rerun {out}")
    return 0
