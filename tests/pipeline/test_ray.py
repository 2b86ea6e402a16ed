"""``hydra/launcher=ray`` on a local Ray cluster that the test starts (loopback only, its own
temp dir, ports and token): the same sweep gives the same results as on joblib, bit for bit,
in the same folders, and resumes the same way."""

from __future__ import annotations

import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from pipeline import isolation, job, ray_worker, sweep

SWEEP = ["-m", "algo=pso,gsa", "seed=0,1", "particles=3", "iterations=3", "duration=0.5", "name=ray4"]
N_JOBS = 4
#: result.json keys that differ between two runs of the same job: when and how long it ran, and
#: the artefacts' checksums (a recording carries its own id and times; the parquet is compared).
VOLATILE = ("wall_time_s", "timings_s", "finished_at", "files")


_handed_out: set[int] = set()


def _free_port() -> int:
    """A free port, never one handed out before: the OS may return a port just closed again,
    and Ray refuses to start when two of its components get the same one."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _handed_out:
            _handed_out.add(port)
            return port


def _ray_env(token: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("EHA_SWEEP_PLAN", "HYDRA_FULL_ERROR", "RAY_ADDRESS") and not k.startswith("RAY_AUTH")}
    env |= {
        "RAY_AUTH_TOKEN": token,  # this cluster's own token, not ~/.ray/auth_token
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",  # a one-node cluster: 127.0.0.1 is not replaced by the LAN address
        "RAY_USAGE_STATS_ENABLED": "0",
        # the fixed ports of Ray's metrics servers, free ones instead (another cluster may hold them)
        "AUTOSCALER_METRIC_PORT": str(_free_port()),
        "DASHBOARD_METRIC_PORT": str(_free_port()),
    }
    return env


def _stop(proc: subprocess.Popen, temp_dir: str) -> None:
    """End the cluster: ``ray start --block`` ends its processes on SIGTERM; anything left that
    names our temp dir (a worker) is killed by pid."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if temp_dir.encode() in (entry / "cmdline").read_bytes():
                os.kill(int(entry.name), signal.SIGKILL)
        except (OSError, ProcessLookupError):
            pass


@pytest.fixture(scope="module")
def ray_cluster():
    """A one-node Ray cluster on 127.0.0.1 with 2 CPUs: (address, env for the launcher, the
    folder its processes run in)."""
    pytest.importorskip("ray", reason="ray is not installed: the `ray` extra (pip install -e '.[ray]', "
                                      "part of the test extra) brings it")
    pytest.importorskip("hydra_plugins.hydra_ray_launcher",
                        reason="hydra-ray-launcher is not installed: the `ray` extra brings it")
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.skip(f"the `ray` command is not beside {sys.executable}")
    # short: Ray's socket paths under it must stay within the 107 bytes of a Unix socket name
    temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")
    home = Path(temp_dir) / "home"  # where `ray start` runs: its workers' own working directory
    home.mkdir()
    env = _ray_env(secrets.token_hex(32))
    port = _free_port()
    log = Path(temp_dir) / "ray-start.log"
    cmd = [str(ray_bin), "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
           "--num-cpus=2", "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={temp_dir}",
           f"--ray-client-server-port={_free_port()}", f"--dashboard-agent-listen-port={_free_port()}",
           f"--dashboard-agent-grpc-port={_free_port()}", f"--runtime-env-agent-port={_free_port()}",
           f"--metrics-export-port={_free_port()}", f"--node-manager-port={_free_port()}",
           f"--object-manager-port={_free_port()}"]
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=home, env=env, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while b"Ray runtime started" not in log.read_bytes():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start failed (status {proc.poll()}):\n{log.read_text(errors='replace')[-3000:]}")
            time.sleep(0.2)
        yield f"127.0.0.1:{port}", env, home
    finally:
        _stop(proc, temp_dir)
        shutil.rmtree(temp_dir, ignore_errors=True)


def _run(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    if env is None:
        env = {k: v for k, v in os.environ.items() if k not in ("EHA_SWEEP_PLAN", "HYDRA_FULL_ERROR")}
    proc = subprocess.run([sys.executable, "-m", "pipeline", "run", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def _results(root: Path) -> dict[str, dict]:
    return {p.parent.name: json.loads(p.read_text()) for p in sorted(root.glob("*/result.json"))}


def _job_files(root: Path) -> dict[Path, tuple[int, bytes]]:
    """Every file in the job folders (.hydra/ too) with its mtime and bytes, but what a job that
    skips may write: its lock's description, and its log (compared without that line)."""
    files = {p: (p.stat().st_mtime_ns, p.read_bytes()) for d in sorted(root.iterdir()) if d.is_dir()
             for p in sorted(d.rglob("*")) if p.is_file() and p.name not in (".lock", "job.log")}
    for log in sorted(root.glob("*/job.log")):
        files[log] = (0, b"".join(line for line in log.read_bytes().splitlines(keepends=True)
                                  if b"up to date, skipped" not in line))
    return files


@pytest.fixture(scope="module")
def sweeps(ray_cluster, tmp_path_factory):
    """The sweep on joblib (the default launcher) and on the Ray cluster, each in its own
    folder; the Ray sweep's output."""
    address, env, _ = ray_cluster
    joblib_cwd, ray_cwd = tmp_path_factory.mktemp("joblib"), tmp_path_factory.mktemp("ray")
    _run(SWEEP, joblib_cwd)
    proc = _run([*SWEEP, "hydra/launcher=ray", f"hydra.launcher.ray.init.address={address}"], ray_cwd, env)
    return joblib_cwd / "outputs" / "ray4", ray_cwd / "outputs" / "ray4", proc


def test_ray_gives_joblibs_results_bit_for_bit(sweeps, ray_cluster):
    joblib_root, ray_root, proc = sweeps
    assert f"{N_JOBS} jobs in outputs/ray4 (0 up to date, skipped; {N_JOBS} to run)" in proc.stdout
    assert f"{N_JOBS} ok, 0 failed, 0 missing (0 skipped as up to date, {N_JOBS} computed)" in proc.stdout
    assert "Traceback" not in proc.stderr and "validated against ConfigStore schema" not in proc.stderr, proc.stderr
    expected, got = _results(joblib_root), _results(ray_root)
    assert len(expected) == N_JOBS and sorted(got) == sorted(expected)
    for name, reference in expected.items():
        result = got[name]
        assert result["status"] == "ok"
        for key in ("config_hash", "best_sse", "history", "best_gains"):
            assert result[key] == reference[key], (name, key)
        assert {k: v for k, v in result.items() if k not in VOLATILE} == \
            {k: v for k, v in reference.items() if k not in VOLATILE}, name
        pd.testing.assert_frame_equal(pd.read_parquet(ray_root / name / "trajectory.parquet"),
                                      pd.read_parquet(joblib_root / name / "trajectory.parquet"), check_exact=True)
        assert (ray_root / name / "recording.rrd").stat().st_size > 0
        # computed in a Ray worker (its lock names the worker), in the launcher's folder, not in
        # the folder the Ray node started in
        lock = json.loads((ray_root / name / ".lock").read_text())
        assert "default_worker.py" in lock["command"], lock
    assert json.loads((ray_root / "sweep.json").read_text())["jobs"] == \
        json.loads((joblib_root / "sweep.json").read_text())["jobs"]
    assert not (ray_cluster[2] / "outputs").exists()


def test_ray_resumes_like_joblib(sweeps, ray_cluster):
    """The same sweep again: every job skipped as up to date, nothing rewritten."""
    _, ray_root, _ = sweeps
    address, env, _ = ray_cluster
    before = _job_files(ray_root)
    proc = _run([*SWEEP, "hydra/launcher=ray", f"hydra.launcher.ray.init.address={address}"],
                ray_root.parent.parent, env)
    assert f"{N_JOBS} jobs in outputs/ray4 ({N_JOBS} up to date, skipped; 0 to run)" in proc.stdout
    assert f"{N_JOBS} ok, 0 failed, 0 missing ({N_JOBS} skipped as up to date, 0 computed)" in proc.stdout
    assert _job_files(ray_root) == before


def test_a_job_on_another_host_neither_signals_nor_watches_the_launcher(monkeypatch):
    """A Ray (or SLURM) node gets the launcher's pid and host: that pid is another process there."""
    monkeypatch.setattr(job, "_watching", False)
    monkeypatch.setenv(isolation.LAUNCHER_PID_ENV, str(os.getppid()))
    monkeypatch.setenv(isolation.LAUNCHER_HOST_ENV, socket.gethostname() + ".elsewhere")
    assert not isolation.launcher_is_local()
    job._watch_launcher()
    assert job._watching is False
    monkeypatch.setenv(isolation.LAUNCHER_HOST_ENV, socket.gethostname())
    assert isolation.launcher_is_local()
    monkeypatch.delenv(isolation.LAUNCHER_HOST_ENV)
    assert isolation.launcher_is_local()  # set by a launcher from before hosts were recorded


def test_a_ray_worker_enters_the_launchers_folder_or_says_why_not(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweep").mkdir()
    monkeypatch.setenv(ray_worker.CWD_ENV, str(tmp_path / "sweep"))
    ray_worker.setup()
    assert Path.cwd() == tmp_path / "sweep"
    monkeypatch.setenv(ray_worker.CWD_ENV, str(tmp_path / "not-mounted"))
    with pytest.raises(RuntimeError, match="every node of the cluster mounts at the same path"):
        ray_worker.setup()


def test_the_ray_launcher_without_its_plugin_is_refused_up_front(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *args: None if name.startswith(
        "hydra_plugins.hydra_ray_launcher") else find_spec(name, *args))
    with pytest.raises(sweep.PlanError, match=r"hydra/launcher=ray needs .* not installed .*pip install -e '\.\[ray\]'"):
        sweep.plan("run", ["-m", "seed=0,1", "hydra/launcher=ray"])
    assert not (tmp_path / "outputs").exists()
