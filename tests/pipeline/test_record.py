"""``python -m pipeline record DIR``: a sweep's jobs in one Rerun file, one recording per job
with the project's application id, named after its folder; bad input refused with exit 2 and
nothing written."""

from __future__ import annotations

import json
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

import pipeline.record as record
from pipeline.recording import APPLICATION_ID, JobRecorder, read_properties, rerun_executable

from test_cli import run_cli

GAINS = ["c1", "c2", "Q", "K"]
BOUNDS = np.array([[0.0, 1e3], [0.0, 1e4], [0.0, 1e5], [0.0, 1e3]])


def _job(folder: Path, seed: int) -> str:
    """A job folder with a result.json and a small recording; returns its recording id."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    with JobRecorder(folder / "recording.rrd", recording_name=f"written as {seed}", gain_names=GAINS,
                     bounds=BOUNDS, u_max=10.0, job={"seed": seed}) as rec:
        for it in range(1, 4):
            rec.log_iteration(it, rng.uniform(BOUNDS[:, 0], BOUNDS[:, 1], (5, 4)), rng.uniform(1, 9, 5), 1.0 / it)
        t = np.arange(200) * 1e-3
        rec.log_trajectory({"t": t, "x1": np.sin(t), "u": np.cos(t)})
        rec.log_result(best_gains=dict(zip(GAINS, [1.0, 2.0, 3.0, 4.0])), best_sse=1.0 / 3)
    (folder / "result.json").write_text(json.dumps({"gain_names": GAINS, "config": {"plant": {"u_max": 10.0}}}))
    [store] = RrdReader(folder / "recording.rrd").recordings()
    return store.recording_id


@pytest.fixture
def sweep_dir(tmp_path) -> tuple[Path, dict[str, str]]:
    """A sweep folder: three jobs its sweep.json lists, one it does not (an earlier sweep's)."""
    root = tmp_path / "outputs" / "demo"
    ids = {name: _job(root / name, seed) for seed, name in enumerate(["msmc_pso_s0", "msmc_pso_s1", "csmc_gsa_s0"])}
    _job(root / "old_sweep_job", 9)
    (root / "sweep.json").write_text(json.dumps({"command": "python -m pipeline run", "overrides": [],
                                                 "jobs": {name: "hash" for name in ids}}))
    return root, ids


def _stores(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
        return reader, reader.recordings(), reader.blueprints()


def test_a_sweep_recording_holds_one_recording_per_job(sweep_dir):
    root, ids = sweep_dir
    out, names = record.write_sweep_recording(root)
    assert out == root / "sweep.rrd" and sorted(names) == sorted(ids)
    reader, recordings, blueprints = _stores(out)
    assert sorted(s.recording_id for s in recordings) == sorted(ids.values())  # the jobs' own ids
    assert {s.application_id for s in recordings} == {APPLICATION_ID}
    assert len(blueprints) == 1 and blueprints[0].application_id == APPLICATION_ID
    for store in recordings:
        entities = {c.entity_path for c in reader.stream(store=store)}
        assert {"/trajectory", "/optimiser/population/c1_c2", "/job"} <= entities
        name = next(n for n, rid in ids.items() if rid == store.recording_id)
        info = [c.to_record_batch().to_pydict() for c in reader.stream(store=store)
                if c.entity_path == "/__properties" and "RecordingInfo:name" in c.to_record_batch().schema.names]
        assert [row["RecordingInfo:name"] for row in info] == [[[name]]]  # renamed after its folder
    # the file is a complete one Rerun accepts
    verify = subprocess.run([rerun_executable(), "rrd", "verify", str(out)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    assert sorted(p.name for p in root.iterdir() if not p.is_dir()) == ["sweep.json", "sweep.rrd"]
    # a job's own recording is untouched
    assert read_properties(root / "msmc_pso_s0" / "recording.rrd")["RecordingInfo"]["name"] == "written as 0"


def test_without_a_manifest_every_job_folder_counts(sweep_dir, tmp_path):
    root, ids = sweep_dir
    (root / "sweep.json").unlink()
    out, names = record.write_sweep_recording(root, tmp_path / "all.rrd")
    assert out == tmp_path / "all.rrd" and sorted(names) == sorted([*ids, "old_sweep_job"])
    assert len(_stores(out)[1]) == 4


def test_jobs_without_a_recording_are_left_out_with_a_warning(sweep_dir):
    root, ids = sweep_dir
    (root / "msmc_pso_s1" / "recording.rrd").write_bytes(b"cut")
    (root / "csmc_gsa_s0" / "recording.rrd").unlink()
    shutil.copytree(root / "msmc_pso_s0", root / "copy_of_s0")
    manifest = json.loads((root / "sweep.json").read_text())
    manifest["jobs"] |= {"copy_of_s0": "hash", "never_ran": "hash"}
    (root / "sweep.json").write_text(json.dumps(manifest))
    warnings_seen: list[str] = []
    out, names = record.write_sweep_recording(root, warn=warnings_seen.append)
    assert names == ["copy_of_s0"] or names == ["msmc_pso_s0"]
    assert len(warnings_seen) == 4, warnings_seen
    assert any("is not a complete Rerun recording" in w for w in warnings_seen)
    assert any("the same recording" in w for w in warnings_seen)
    assert sum("no such recording" in w for w in warnings_seen) == 2


def test_the_record_command(sweep_dir):
    root, ids = sweep_dir
    out = run_cli(["record", str(root)], root)
    assert out.returncode == 0, out.stderr
    assert f"{root / 'sweep.rrd'}: 3 recordings, one per job" in out.stdout
    assert len(_stores(root / "sweep.rrd")[1]) == 3
    helped = run_cli(["record", "--help"], root)
    assert helped.returncode == 0 and "DIR/sweep.rrd" in helped.stdout and "--out" in helped.stdout


@pytest.mark.parametrize("case", ["no folder", "no jobs", "no recordings", "usage"])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, case):
    folder = tmp_path / "sweep"
    if case != "no folder":
        folder.mkdir()
    if case == "no recordings":
        (folder / "job").mkdir()
        (folder / "job" / "result.json").write_text("{}")
    args = ["--bogus"] if case == "usage" else [str(folder)]
    assert record.main(args) == 2
    assert not (folder / "sweep.rrd").exists()
    assert not list(tmp_path.rglob("*.tmp")) and not list(tmp_path.rglob("sweep.rrd"))


def test_bad_input_messages(tmp_path, capsys):
    assert record.main([str(tmp_path / "missing")]) == 2
    assert f"error: record: no such folder: {tmp_path / 'missing'}" in capsys.readouterr().err
    assert record.main([str(tmp_path)]) == 2
    assert "error: record: no jobs in" in capsys.readouterr().err


def test_a_failed_merge_leaves_nothing(sweep_dir, monkeypatch):
    root, _ = sweep_dir
    real = subprocess.run

    def failing(cmd, *args, **kwargs):
        if "merge" in cmd:
            Path(cmd[cmd.index("-o") + 1]).write_bytes(b"half")
            return subprocess.CompletedProcess(cmd, 1, "", "merge: out of memory")
        return real(cmd, *args, **kwargs)

    monkeypatch.setattr(record.subprocess, "run", failing)
    with pytest.raises(record.SweepRecordError, match="merge failed.*out of memory"):
        record.write_sweep_recording(root)
    assert not (root / "sweep.rrd").exists() and not list(root.glob(".sweep.rrd.*.tmp"))
