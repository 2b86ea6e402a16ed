"""End to end through the real CLI (subprocesses): a tiny sweep with the joblib launcher, its
results, tables, figures and recordings; determinism across runs, worker counts and the
submitit local launcher; resume; up-front refusal of bad overrides; ``evaluate``."""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from pipeline import sweep
from pipeline.recording import read_recording, recorded_trajectory

from test_recording import assert_thinned

SWEEP = ["-m", "controller=msmc,csmc", "algo=pso,gsa,psogsa", "particles=3", "iterations=2",
         "duration=1.0", "name=tiny"]
N_JOBS = 6
TIMING_COLUMNS = ("wall_time_s",)


def run_cli(args: list[str], cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in (sweep.PLAN_ENV, "HYDRA_FULL_ERROR")}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def job_dirs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.glob("*/result.json"))


def table_bytes(out: Path) -> dict[str, bytes]:
    """Every table file; results.csv without its timing columns, results.parquet as CSV."""
    files = {}
    for path in sorted(out.iterdir()):
        if path.name == "results.parquet":
            continue
        data = path.read_bytes()
        if path.name == "results.csv":
            df = pd.read_csv(io.BytesIO(data)).drop(columns=list(TIMING_COLUMNS))
            data = df.to_csv(index=False).encode()
        files[path.name] = data
    parquet = pd.read_parquet(out / "results.parquet").drop(columns=list(TIMING_COLUMNS))
    files["results.parquet(no timing)"] = parquet.to_csv(index=False).encode()
    return files


def best_of(root: Path) -> dict[str, tuple]:
    out = {}
    for d in job_dirs(root):
        r = json.loads((d / "result.json").read_text())
        out[d.name] = (r["best_gains"], r["best_sse"], r["history"], r["config_hash"])
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """The tiny sweep with joblib (2 workers, then 1 worker) and with submitit_local, each in
    its own folder, plus tables and figures of each."""
    folders = {}
    for label, extra in (("joblib2", ["hydra.launcher.n_jobs=2"]),
                         ("joblib1", ["hydra.launcher.n_jobs=1"]),
                         ("submitit", ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10",
                                       "hydra.launcher.cpus_per_task=1"])):
        cwd = tmp_path_factory.mktemp(label)
        proc = run_cli(["run", *SWEEP, *extra], cwd)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        (cwd / "run.out").write_text(proc.stdout + "\n----\n" + proc.stderr)
        proc = run_cli(["tables", "outputs/tiny"], cwd)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        folders[label] = cwd
    proc = run_cli(["figures", "outputs/tiny"], folders["joblib2"])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return folders


def test_job_results_parse_and_match_their_configs(runs, monkeypatch):
    cwd = runs["joblib2"]
    root = cwd / "outputs" / "tiny"
    monkeypatch.chdir(cwd)
    planned = {job.job_dir.name: job for job in sweep.plan("run", SWEEP).jobs}
    dirs = job_dirs(root)
    assert sorted(d.name for d in dirs) == sorted(planned) and len(dirs) == N_JOBS
    for d in dirs:
        result = json.loads((d / "result.json").read_text())
        cfg = yaml.safe_load((d / ".hydra" / "config.yaml").read_text())
        assert result["status"] == "ok" and result["error"] is None
        assert result["config_hash"] == planned[d.name].config_hash
        assert result["controller"] == cfg["controller"]["name"]
        assert result["algo"] == cfg["algo"]["name"] and result["variant"] == cfg["algo"]["variant"]
        for key in ("particles", "iterations", "disturbance", "seed"):
            assert result[key] == cfg[key], key
        assert result["bounds"] == cfg["controller"]["bounds"]
        assert set(result["best_gains"]) == {"c1", "c2", "Q", "K"}
        for gain, value in result["best_gains"].items():
            low, high = result["bounds"][gain]
            assert low <= value <= high
        assert math.isfinite(result["best_sse"]) and result["best_sse"] == min(result["history"])
        assert len(result["history"]) == cfg["iterations"]
        assert result["evaluations"] == cfg["particles"] * cfg["iterations"]
        assert 0 <= result["diverged_evaluations"] <= result["evaluations"]
        assert result["metrics"]["sse"] == pytest.approx(result["best_sse"], rel=1e-9)
        assert result["wall_time_s"] > 0 and result["version"]
        # where the job's time went: each part >= 0, together its wall time
        assert {"simulation", "optimiser", "recording", "validation", "other"} <= set(result["timings_s"])
        assert min(result["timings_s"].values()) >= 0
        assert sum(result["timings_s"].values()) == pytest.approx(result["wall_time_s"], abs=2e-3)
        assert not list(d.glob(".*.tmp"))


def test_tables_have_the_papers_shape_and_the_job_values(runs):
    out = runs["joblib2"] / "outputs" / "tables"
    results = {(r["controller"], r["algo"]): r for r in
               (json.loads((d / "result.json").read_text()) for d in job_dirs(runs["joblib2"] / "outputs" / "tiny"))}
    t2 = pd.read_csv(out / "table2.csv")
    assert list(t2.columns[:2]) == ["particles", "iterations"]
    assert t2[["particles", "iterations"]].values.tolist() == [[3, 2]]
    for controller in ("csmc", "msmc"):
        for algo in ("pso", "gsa", "psogsa"):
            for stat in ("median", "iqr", "best", "n", "paper"):
                assert f"{controller}/{algo}/{stat}" in t2.columns
            sse = results[(controller, algo)]["best_sse"]
            assert t2[f"{controller}/{algo}/median"].iloc[0] == sse
            assert t2[f"{controller}/{algo}/best"].iloc[0] == sse
            assert t2[f"{controller}/{algo}/n"].iloc[0] == 1
    t3 = pd.read_csv(out / "table3.csv")
    assert len(t3) == 6 and {"controller", "algo", "best"} <= set(t3.columns)
    for row in t3.itertuples():
        assert row.best == results[(row.controller, row.algo)]["best_sse"]
    res = pd.read_csv(out / "results.csv")
    assert len(res) == N_JOBS and set(res["status"]) == {"ok"}
    for row in res.itertuples():
        r = results[(row.controller, row.algo)]
        assert row.best_sse == r["best_sse"] and row.c1 == r["best_gains"]["c1"]
    assert pd.read_csv(out / "failed_jobs.csv").empty
    for name in ("table2.md", "table2.tex", "table3.md", "table3.tex"):
        assert (out / name).stat().st_size > 0


def test_figures_are_non_empty_pngs(runs):
    pngs = sorted((runs["joblib2"] / "outputs" / "figures").glob("*.png"))
    assert len(pngs) >= 2
    for png in pngs:
        data = png.read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n", png


def test_recordings_read_back_with_the_logged_series(runs):
    for d in job_dirs(runs["joblib2"] / "outputs" / "tiny"):
        result = json.loads((d / "result.json").read_text())
        traj = pd.read_parquet(d / "trajectory.parquet")
        rec = read_recording(d / "recording.rrd")
        best = rec["optimiser/best_cost"]
        assert len(best) == result["iterations"]
        assert best["Scalars:scalars"].tolist() == pytest.approx(result["history"])
        assert len(rec["optimiser/population/c1_c2"]) == result["iterations"]
        assert all(len(p) == result["particles"] for p in rec["optimiser/population/c1_c2"]["Points2D:positions"])
        # the parquet: every sample, t in float64, the signals in float32; the SSE sums back
        assert traj["t"].dtype == "float64" and traj["e"].dtype == "float32"
        e = traj["e"].to_numpy(dtype=float)
        assert float(e @ e) == pytest.approx(result["nominal_sse"], rel=1e-6)
        # the recording: the same run thinned to within 1e-5 of each signal's range, its values
        # those of the parquet
        recorded = recorded_trajectory(rec)
        assert 2 <= len(recorded) <= len(traj)
        assert_thinned(recorded, traj["t"].to_numpy(),
                       {c: traj[c].to_numpy() for c in ("r", "x1", "e", "x2", "x3", "u", "S")})


def test_same_results_across_runs_workers_and_launchers(runs):
    reference = best_of(runs["joblib2"] / "outputs" / "tiny")
    assert len(reference) == N_JOBS
    for label in ("joblib1", "submitit"):
        assert best_of(runs[label] / "outputs" / "tiny") == reference, label
    tables = table_bytes(runs["joblib2"] / "outputs" / "tables")
    for label in ("joblib1", "submitit"):
        assert table_bytes(runs[label] / "outputs" / "tables") == tables, label


def test_submitit_uses_the_same_folders_and_reports_progress(runs):
    names = [d.name for d in job_dirs(runs["joblib2"] / "outputs" / "tiny")]
    assert [d.name for d in job_dirs(runs["submitit"] / "outputs" / "tiny")] == names
    assert (runs["submitit"] / "outputs" / "tiny" / ".submitit").is_dir()
    for label in runs:
        text = (runs[label] / "run.out").read_text()
        assert f"{N_JOBS} jobs in outputs/tiny (0 up to date, skipped; {N_JOBS} to run)" in text
        assert f"sweep progress: {N_JOBS}/{N_JOBS} jobs done" in text, label
        assert f"{N_JOBS} ok, 0 failed, 0 missing" in text
    # Each job logs its iterations (in the job's own log with any launcher).
    log = (runs["joblib2"] / "outputs" / "tiny" / names[0] / "job.log").read_text()
    assert "iteration 1/2" in log and "iteration 2/2" in log


def test_resume_skips_finished_jobs_and_refuses_changed_config(runs):
    cwd = runs["joblib1"]
    root = cwd / "outputs" / "tiny"
    before = {d.name: (d / "result.json").stat().st_mtime_ns for d in job_dirs(root)}
    proc = run_cli(["run", *SWEEP], cwd)
    assert proc.returncode == 0, proc.stderr
    assert f"({N_JOBS} up to date, skipped; 0 to run)" in proc.stdout
    assert f"{N_JOBS} skipped as up to date, 0 computed" in proc.stdout
    assert {d.name: (d / "result.json").stat().st_mtime_ns for d in job_dirs(root)} == before
    # A changed config in the same folders (duration is not in the folder name) is refused:
    # nothing runs, the finished results stay.
    changed = [a if a != "duration=1.0" else "duration=0.5" for a in SWEEP] + ["algo=pso"]
    proc = run_cli(["run", *changed], cwd)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "2 job folder(s) hold a finished result of another config" in proc.stderr
    assert "duration: 1.0 there, 0.5 here" in proc.stderr and "force=true" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert {d.name: (d / "result.json").stat().st_mtime_ns for d in job_dirs(root)} == before
    # force=true replaces them, and recomputes even an up-to-date job.
    for _ in range(2):
        proc = run_cli(["run", *changed, "force=true"], cwd)
        assert proc.returncode == 0 and "0 skipped as up to date, 2 computed" in proc.stdout
    pso = [d for d in job_dirs(root) if "_pso-" in d.name]
    for d in pso:
        assert json.loads((d / "result.json").read_text())["config"]["duration"] == 0.5


BAD_OVERRIDES = [
    ("algo=foo", ["algo", "'gsa'", "'pso'", "'psogsa'"]),
    ("particles=0", ["particles", ">= 1"]),
    ("controller.bounds.c1=[10,1]", ["controller.bounds.c1", "lower bound"]),
    ("particles=many", ["particles must be an integer", "'many'"]),
    ("disturbance=heavy", ["disturbance must be a number"]),
]


@pytest.mark.parametrize(("override", "needles"), BAD_OVERRIDES, ids=[o for o, _ in BAD_OVERRIDES])
def test_bad_override_stops_before_any_job(tmp_path, override, needles):
    proc = run_cli(["run", "-m", "algo=pso,gsa", "particles=2", "iterations=1", "duration=0.5", override], tmp_path)
    assert proc.returncode == 2
    for needle in needles:
        assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "outputs").exists()


def test_evaluate_prints_metrics_json(tmp_path):
    proc = run_cli(["evaluate", "controller=msmc", "gains=[500,5000,50000,500]", "duration=1.0"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(proc.stdout.strip().splitlines()[-1])
    assert metrics["controller"] == "msmc" and metrics["status"] == "ok"
    assert metrics["gains"] == {"c1": 500.0, "c2": 5000.0, "Q": 50000.0, "K": 500.0}
    for key in ("sse", "ise", "iae", "itae", "max_abs_error", "chattering", "control_energy", "saturated_fraction"):
        assert math.isfinite(metrics[key]), key
    assert Path(metrics["plot"]).read_bytes()[:4] == b"\x89PNG"


BAD_EVALUATE = [
    (["gains=[1,2,3]"], ["gains", "4 finite numbers", "[c1,c2,Q,K]"]),
    (["gains=[1,2,3,nan]"], ["gains", "4 finite numbers"]),
    (["gains=[1,2,3,4]", "duration=-1"], ["duration", "> 0"]),
    (["gains=[1,2,3,4]", "controller=pid"], ["controller must be one of", "'csmc'", "'msmc'"]),
]


@pytest.mark.parametrize(("args", "needles"), BAD_EVALUATE, ids=["3 gains", "nan", "duration", "controller"])
def test_evaluate_bad_input(tmp_path, args, needles):
    proc = run_cli(["evaluate", *args], tmp_path)
    assert proc.returncode != 0
    for needle in needles:
        assert needle in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "outputs").exists()


def test_unknown_command_and_usage(tmp_path):
    proc = run_cli(["tune"], tmp_path)
    assert proc.returncode == 2 and "valid commands: run, evaluate, tables, figures" in proc.stderr


_EXIT = """
import gc, runpy, sys
sys.argv = ["pipeline", "tables", "--help"]
try:
    runpy.run_module("pipeline", run_name="__main__")
except SystemExit as exc:
    print(exc.code, gc.get_freeze_count() > 100_000)
"""


def test_the_cli_leaves_its_heap_out_of_the_interpreters_last_collection():
    # that collection, of numba's, LLVM's and Hydra's objects, took 0.5-0.6 s of every command's exit
    out = subprocess.run([sys.executable, "-c", _EXIT], capture_output=True, text=True, check=True).stdout
    assert out.split()[-2:] == ["0", "True"]
