"""Small outputs: what a job's folder weighs (a per-sample budget on a small job, 800 KB for a
default one), and jobs written in the earlier artefact format rewritten small when a sweep
skips them, without recomputing anything."""

from __future__ import annotations

import errno
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra.core.global_hydra import GlobalHydra

import pipeline.job as job_module
import pipeline.results as results_module
from pipeline import sweep
from pipeline.config import register_schemas
from pipeline.io import StorageError
from pipeline.job import run_job
from pipeline.recording import TRAJECTORY_SERIES, read_recording, recorded_trajectory
from pipeline.results import ARTEFACT_FORMAT, ARTEFACTS, file_record, load_result, migrate_artefacts

from test_cli import job_dirs, run_cli
from test_recording import Format1Recorder, assert_same_optimiser, assert_thinned

#: What a default job's folder (25 particles x 50 iterations, 8 s at 1 ms) may weigh, bytes.
DEFAULT_JOB_BUDGET = 800_000
#: The budget of a job folder: its fixed part (the blueprint, the series styling, result.json,
#: Hydra's record and the log), and bytes per simulated sample (the parquet and the recorded
#: trajectory) and per evaluation (a particle of an iteration, in two gain planes).
BASE_BYTES = 200_000
BYTES_PER_SAMPLE = 60
BYTES_PER_EVALUATION = 80
#: Keys that converting a job's artefacts may add or change in its result.json.
CONVERSION_KEYS = {"files", "artefact_format"}

SMALL = ["particles=5", "iterations=4", "duration=2.0"]
TINY = ["particles=3", "iterations=2", "duration=1.0"]


def budget(samples: int, evaluations: int) -> int:
    return BASE_BYTES + BYTES_PER_SAMPLE * samples + BYTES_PER_EVALUATION * evaluations


def folder_bytes(folder: Path) -> dict[str, int]:
    """Bytes of each file of a job folder (``.hydra/`` as one), and their ``total``."""
    sizes: dict[str, int] = {}
    for path in folder.rglob("*"):
        if path.is_file():
            key = path.name if path.parent == folder else path.parent.relative_to(folder).parts[0] + "/"
            sizes[key] = sizes.get(key, 0) + path.stat().st_size
    sizes["total"] = sum(sizes.values())
    return sizes


def _samples(result: dict) -> int:
    return int(round(result["scenario"]["duration"] / result["scenario"]["sample_time"]))


def test_the_budget_holds_a_default_job_to_800_kb():
    assert budget(8001, 25 * 50) <= DEFAULT_JOB_BUDGET


def test_a_small_job_stays_within_the_per_sample_budget(tmp_path):
    out = run_cli(["run", *SMALL, "name=small"], tmp_path)
    assert out.returncode == 0, out.stderr
    (folder,) = job_dirs(tmp_path / "outputs" / "small")
    result = load_result(folder / "result.json")
    sizes = folder_bytes(folder)
    limit = budget(_samples(result), result["evaluations"])
    assert sizes["total"] <= limit, (sizes, limit)
    assert result["artefact_format"] == ARTEFACT_FORMAT
    assert {n: file_record(folder / n) for n in ARTEFACTS} == result["files"]


@pytest.mark.slow
def test_a_default_job_folder_is_at_most_800_kb(tmp_path):
    out = run_cli(["run", "name=default"], tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr
    (folder,) = job_dirs(tmp_path / "outputs" / "default")
    result = load_result(folder / "result.json")
    assert (result["particles"], result["iterations"], _samples(result)) == (25, 50, 8000)
    sizes = folder_bytes(folder)
    print("default job folder:", json.dumps(sizes))
    assert sizes["total"] <= DEFAULT_JOB_BUDGET, sizes
    assert sizes["total"] <= budget(_samples(result) + 1, result["evaluations"]), sizes
    # what a user inspects is there: every sample in the parquet, the SSE sums back from it,
    # the run in the recording within 1e-5 of each signal's range
    traj = pd.read_parquet(folder / "trajectory.parquet")
    assert len(traj) == 8000
    e = traj["e"].to_numpy(dtype=float)
    assert float(e @ e) == pytest.approx(result["nominal_sse"], rel=1e-6)
    assert_thinned(recorded_trajectory(folder / "recording.rrd"), traj["t"].to_numpy(),
                   {c: traj[c].to_numpy() for c in TRAJECTORY_SERIES})
    rec = read_recording(folder / "recording.rrd")
    assert len(rec["optimiser/population/c1_c2"]) == 50


# -- the earlier format ---------------------------------------------------------------------
def _old_writer(frame, path) -> None:
    """How the earlier format wrote trajectory.parquet."""
    frame.to_parquet(path, index=False)


def _compose(overrides: list[str]):
    register_schemas()
    try:
        return sweep._compose("config", overrides)
    finally:
        GlobalHydra.instance().clear()


def _write_format1_jobs(root: Path, overrides: list[str], monkeypatch, keep_files=(True,)) -> list[Path]:
    """Jobs computed and written as the earlier format did (float64 snappy parquet, every
    trajectory sample on its own entity, a chunk per batcher tick; no ``artefact_format``,
    and, for ``keep_files`` False, no ``files`` either, as the first grid wrote them), in the
    folders ``python -m pipeline run -m <overrides>`` uses under ``root``."""
    monkeypatch.chdir(root)
    planned = sweep.plan("run", ["-m", *overrides])
    folders = []
    with monkeypatch.context() as m:
        m.setattr(job_module, "write_trajectory", _old_writer)
        m.setattr(job_module, "JobRecorder", Format1Recorder)
        for job, keep in zip(planned.jobs, keep_files, strict=True):
            # in this process: a forked child would inherit Rerun's state from other tests
            cfg = _compose([*job.overrides, "runner.isolate=false"])
            result = run_job(cfg, job.job_dir)
            assert result["status"] == "ok" and not result["skipped"]
            result = load_result(job.job_dir / "result.json")
            result.pop("artefact_format")
            if not keep:
                result.pop("files")
            (job.job_dir / "result.json").write_text(json.dumps(result, indent=2, sort_keys=True))
            folders.append(root / job.job_dir)
    for folder in folders:
        assert pd.read_parquet(folder / "trajectory.parquet")["x1"].dtype == "float64"
        assert len(read_recording(folder / "recording.rrd")["trajectory/position/x1"]) == _samples(result)
    return folders


def _snapshot(folder: Path) -> dict:
    return {"result": load_result(folder / "result.json"),
            "parquet": pd.read_parquet(folder / "trajectory.parquet"),
            "recording": read_recording(folder / "recording.rrd"),
            "sizes": folder_bytes(folder)}


def assert_converted(folder: Path, before: dict, shrink: float = 1.0) -> None:
    """``folder`` holds ``before``'s job in today's format: the same result (but ``files`` and
    ``artefact_format``), the same samples in float32, the same optimiser recording, the run
    thinned, every checksum recorded, each artefact ``shrink`` times smaller or more; no
    temporary file left."""
    result = load_result(folder / "result.json")
    old = before["result"]
    assert {k for k in set(result) | set(old) if result.get(k) != old.get(k)} <= CONVERSION_KEYS
    assert result["artefact_format"] == ARTEFACT_FORMAT
    assert result["files"] == {name: file_record(folder / name) for name in ARTEFACTS}
    traj, old_traj = pd.read_parquet(folder / "trajectory.parquet"), before["parquet"]
    assert list(traj.columns) == list(old_traj.columns)
    np.testing.assert_array_equal(traj["t"].to_numpy(), old_traj["t"].to_numpy())
    for column in old_traj.columns.drop("t"):
        assert traj[column].dtype == "float32"
        np.testing.assert_array_equal(traj[column].to_numpy(), old_traj[column].to_numpy(np.float32))
    rec, old_rec = read_recording(folder / "recording.rrd"), before["recording"]
    # the optimiser's progress as it was, in today's layout (the population as box fractions)
    assert_same_optimiser(old_rec, rec, result["gain_names"], [result["bounds"][g] for g in result["gain_names"]])
    assert_thinned(recorded_trajectory(rec), old_traj["t"].to_numpy(),
                   {c: old_traj[c].to_numpy() for c in TRAJECTORY_SERIES})
    after = folder_bytes(folder)
    for name in ARTEFACTS:
        assert after[name] * shrink < before["sizes"][name], (name, after[name], before["sizes"][name])
    assert not list(folder.glob(".*.tmp"))


def test_a_job_of_the_earlier_format_is_rewritten_small_when_skipped(tmp_path, monkeypatch):
    # seed 0 as checksummed results were written, seed 1 as the first grid's (no "files")
    folders = _write_format1_jobs(tmp_path, [*TINY, "seed=0,1", "name=old"], monkeypatch, (True, False))
    before = {f: _snapshot(f) for f in folders}
    out = run_cli(["run", "-m", *TINY, "seed=0,1", "name=old"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert "2 ok, 0 failed, 0 missing (2 skipped as up to date, 0 computed)" in out.stdout
    for folder in folders:
        assert_converted(folder, before[folder])
        log = (folder / "job.log").read_text() if (folder / "job.log").exists() else out.stderr
        assert f"artefacts rewritten in format {ARTEFACT_FORMAT}" in log
    # converted once: the next run leaves every byte as it is
    converted = {f: {n: (f / n).read_bytes() for n in ("result.json", *ARTEFACTS)} for f in folders}
    again = run_cli(["run", "-m", *TINY, "seed=0,1", "name=old"], tmp_path)
    assert again.returncode == 0, again.stderr
    for folder in folders:
        assert {n: (folder / n).read_bytes() for n in ("result.json", *ARTEFACTS)} == converted[folder]


def test_a_conversion_that_fails_keeps_the_job_as_it_was(tmp_path, monkeypatch, caplog):
    (folder,) = _write_format1_jobs(tmp_path, [*TINY, "name=failing"], monkeypatch)
    files = {n: (folder / n).read_bytes() for n in ("result.json", *ARTEFACTS)}

    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the conversion")

    monkeypatch.setattr(job_module, "migrate_artefacts", broken)
    cfg = _compose([*sweep.plan("run", ["-m", *TINY, "name=failing"]).jobs[0].overrides, "runner.isolate=false"])
    with caplog.at_level(logging.WARNING, logger="pipeline.job"):
        result = run_job(cfg, folder)
    assert result["skipped"] and result["best_sse"] == json.loads(files["result.json"])["best_sse"]
    assert "artefacts kept in format 1, not converted: RuntimeError: a bug in the conversion" in caplog.text
    assert {n: (folder / n).read_bytes() for n in ("result.json", *ARTEFACTS)} == files


def test_a_conversion_without_space_stops_with_a_storage_error(tmp_path, monkeypatch):
    (folder,) = _write_format1_jobs(tmp_path, [*TINY, "name=full"], monkeypatch)
    files = {n: (folder / n).read_bytes() for n in ("result.json", *ARTEFACTS)}

    def no_space(frame, path):
        Path(path).write_bytes(b"part")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(results_module, "write_trajectory", no_space)
    cfg = _compose([*sweep.plan("run", ["-m", *TINY, "name=full"]).jobs[0].overrides, "runner.isolate=false"])
    with pytest.raises(StorageError, match="No space left"):
        run_job(cfg, folder)
    assert {n: (folder / n).read_bytes() for n in ("result.json", *ARTEFACTS)} == files
    assert not list(folder.glob(".*.tmp"))


def test_an_unreadable_job_of_the_earlier_format_without_checksums_is_computed_again(tmp_path, monkeypatch):
    (folder,) = _write_format1_jobs(tmp_path, [*TINY, "name=cut"], monkeypatch, (False,))
    best = load_result(folder / "result.json")["best_sse"]
    rrd = folder / "recording.rrd"
    rrd.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    cfg = _compose([*sweep.plan("run", ["-m", *TINY, "name=cut"]).jobs[0].overrides, "runner.isolate=false"])
    result = run_job(cfg, folder)
    assert not result["skipped"] and result["best_sse"] == best
    assert load_result(folder / "result.json")["artefact_format"] == ARTEFACT_FORMAT


GRID = Path(__file__).resolve().parents[2] / "outputs" / "grid"
REAL_JOBS = ("msmc_psogsa-paper_i25_t50_F10500.0_s0", "csmc_pso-paper_i25_t50_F10500.0_s3",
             "csmc_gsa-paper_i10_t10_F10500.0_s0")


@pytest.mark.skipif(not all((GRID / j / "result.json").is_file() for j in REAL_JOBS),
                    reason="needs the grid's results (dvc pull)")
def test_real_jobs_of_the_grid_convert_on_copies(tmp_path):
    for name in REAL_JOBS:
        folder = tmp_path / name
        shutil.copytree(GRID / name, folder)
        result = load_result(folder / "result.json")
        if result.get("artefact_format", 1) == ARTEFACT_FORMAT:
            pytest.skip("the grid is converted already")
        before = _snapshot(folder)
        migrate_artefacts(folder, result)
        assert_converted(folder, before, shrink=2.0)
        print(name, "before", json.dumps(before["sizes"]), "after", json.dumps(folder_bytes(folder)))
