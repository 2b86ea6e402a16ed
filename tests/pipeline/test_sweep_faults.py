"""Fault tolerance through the real CLI: a sweep killed with SIGKILL and resumed, corrupted
results, a job forced to fail next to healthy ones."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from pipeline import sweep
from pipeline.results import load_result

from test_cli import job_dirs, run_cli, table_bytes

KILL_SWEEP = ["-m", "algo=pso,gsa,psogsa", "seed=0,1", "particles=4", "iterations=25", "duration=1.0",
              "name=kill", "hydra.launcher.n_jobs=2"]


def _valid_results(root: Path) -> list[Path]:
    return [p for p in sorted(root.glob("*/result.json")) if load_result(p) is not None]


def test_sigkill_midway_then_resume(tmp_path):
    killed, reference = tmp_path / "killed", tmp_path / "reference"
    killed.mkdir()
    reference.mkdir()
    env = {k: v for k, v in os.environ.items() if k != sweep.PLAN_ENV}
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "run", *KILL_SWEEP], cwd=killed, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    root = killed / "outputs" / "kill"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not _valid_results(root) and proc.poll() is None:
            time.sleep(0.02)
    finally:
        # The whole process group: the launcher and its loky workers.
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    finished = len(_valid_results(root))
    assert 0 < finished < 6, f"kill did not land midway ({finished} of 6 jobs finished)"

    again = run_cli(["run", *KILL_SWEEP], killed)
    assert again.returncode == 0, again.stderr
    assert f"({finished} up to date, skipped; {6 - finished} to run)" in again.stdout
    assert f"6 ok, 0 failed, 0 missing ({finished} skipped as up to date" in again.stdout
    dirs = job_dirs(root)
    assert len(dirs) == 6
    for d in dirs:
        assert load_result(d / "result.json")["status"] == "ok"
        assert len(list(d.glob("result*.json"))) == 1
        assert not list(d.glob(".*.tmp")), list(d.glob(".*.tmp"))
        assert (d / "recording.rrd").stat().st_size > 0

    clean = run_cli(["run", *KILL_SWEEP], reference)
    assert clean.returncode == 0, clean.stderr
    for cwd in (killed, reference):
        assert run_cli(["tables", "outputs/kill"], cwd).returncode == 0
    assert table_bytes(killed / "outputs" / "tables") == table_bytes(reference / "outputs" / "tables")


SMALL = ["-m", "algo=pso,gsa,psogsa", "particles=2", "iterations=2", "duration=1.0", "name=small"]


def test_corrupted_results_are_recomputed(tmp_path):
    first = run_cli(["run", *SMALL], tmp_path)
    assert first.returncode == 0, first.stderr
    root = tmp_path / "outputs" / "small"
    pso, gsa, psogsa = (next(d for d in job_dirs(root) if f"_{a}-" in d.name) for a in ("pso", "gsa", "psogsa"))
    good = (pso / "result.json").read_text()
    (pso / "result.json").write_text(good[: len(good) // 3])  # truncated
    data = json.loads((gsa / "result.json").read_text())
    gsa_sse = data.pop("best_sse")
    (gsa / "result.json").write_text(json.dumps(data))  # parses, but incomplete
    (psogsa / ".result.json.deadbeef.tmp").write_text("{")  # stale temp of a killed write
    again = run_cli(["run", *SMALL], tmp_path)
    assert again.returncode == 0, again.stderr
    assert "(1 up to date, skipped; 2 to run)" in again.stdout
    def untimed(text: str) -> dict:
        # a recording carries a random recording id, so its checksum differs between runs
        return {k: v for k, v in json.loads(text).items() if k not in ("wall_time_s", "timings_s", "finished_at", "files")}

    assert untimed((pso / "result.json").read_text()) == untimed(good)
    assert load_result(gsa / "result.json")["best_sse"] == gsa_sse  # recomputed, same value
    assert not (psogsa / ".result.json.deadbeef.tmp").exists()


def test_failing_job_is_reported_and_does_not_stop_neighbours(tmp_path):
    args = ["-m", "disturbance=1e9,10500", "plant.u_max=0.001", "particles=2", "iterations=2",
            "duration=1.0", "name=faulty"]
    proc = run_cli(["run", *args], tmp_path)
    assert proc.returncode == 1
    assert "1 ok, 1 failed, 0 missing" in proc.stderr
    assert "sweep incomplete" in proc.stderr and "AllDiverged" in proc.stderr
    root = tmp_path / "outputs" / "faulty"
    results = {d.name: json.loads((d / "result.json").read_text()) for d in job_dirs(root)}
    bad = next(r for r in results.values() if r["disturbance"] == 1e9)
    ok = next(r for r in results.values() if r["disturbance"] == 10500.0)
    assert bad["status"] == "failed" and "diverged" in bad["error"]
    assert bad["best_gains"] is None and bad["best_sse"] is None
    assert ok["status"] == "ok" and ok["best_sse"] > 0
    failed_dir = next(d for d in job_dirs(root) if "F1000000000.0" in d.name)
    assert not (failed_dir / "recording.rrd").exists() and not list(failed_dir.glob(".*.tmp"))

    tables = run_cli(["tables", "outputs/faulty"], tmp_path)
    assert tables.returncode == 1
    assert "1 failed" in tables.stdout and "failed: " in tables.stdout and "diverged" in tables.stdout
    failed = pd.read_csv(tmp_path / "outputs" / "tables" / "failed_jobs.csv")
    assert len(failed) == 1 and failed["status"].iloc[0] == "failed"
    assert failed["disturbance"].iloc[0] == 1e9
