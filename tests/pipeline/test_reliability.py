"""Nothing lost, nothing hangs: each fault reproduced through the real CLI (subprocesses), and
what must hold after it: nothing finished is lost, the sweep ends, the message is clear, the
exit status is right."""

from __future__ import annotations

import contextlib
import json
import math
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline import sweep
from pipeline.locks import holder
from pipeline.results import load_result

from test_cli import job_dirs, run_cli

TINY = ["particles=3", "iterations=2", "duration=1.0"]
# Long enough to be caught mid-run (about 1.5 s a job), short enough for a test.
SLOWER = ["particles=10", "iterations=30", "duration=2.0"]
# A tuning that lasts about a second (2000 runs of 2 s), so that a kill after its first iteration
# lands mid-tuning: SLOWER's 300 runs can be done by then.
KILLABLE = ["particles=10", "iterations=200", "duration=2.0"]


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in (sweep.PLAN_ENV, "HYDRA_FULL_ERROR")}


def _start(args: list[str], cwd: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline", "run", *args], cwd=cwd, env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs)


def _wait_for_holder(root: Path, key: str, timeout: float = 60.0) -> tuple[Path, dict]:
    """The first job folder under ``root`` whose lock names a ``key`` pid (a running job)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for d in sorted(root.glob("*/")):
            info = holder(d)
            if info.get(key):
                return d, info
        time.sleep(0.02)
    raise AssertionError(f"no running job under {root} within {timeout} s")


def _wait_for_iteration(job_dir: Path, timeout: float = 60.0) -> None:
    """Until the job in ``job_dir`` has logged its first iteration, which it sends to its
    worker before it logs it: a fixed wait can end before a loaded machine's first iteration."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with contextlib.suppress(FileNotFoundError):
            if "iteration 1/" in (job_dir / "job.log").read_text():
                return
        time.sleep(0.01)
    raise AssertionError(f"no iteration logged in {job_dir / 'job.log'} within {timeout} s")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return True


def _ok_results(root: Path) -> dict[str, dict]:
    return {d.name: load_result(d / "result.json") for d in job_dirs(root)
            if (load_result(d / "result.json") or {}).get("status") == "ok"}


# -- a changed config under the same name --------------------------------------------------
def test_changed_config_under_the_same_name_is_refused_and_nothing_is_lost(tmp_path):
    first = run_cli(["run", *TINY, "name=ow"], tmp_path)
    assert first.returncode == 0, first.stderr
    (job,) = job_dirs(tmp_path / "outputs" / "ow")
    before = {p.name: p.read_bytes() for p in job.iterdir() if p.is_file() and p.name != ".lock"}

    again = run_cli(["run", *[a.replace("duration=1.0", "duration=2.0") for a in TINY], "name=ow"], tmp_path)
    assert again.returncode == 2
    assert "hold a finished result of another config" in again.stderr
    assert "duration: 1.0 there, 2.0 here" in again.stderr
    assert "name=" in again.stderr and "force=true" in again.stderr
    assert "Traceback" not in again.stderr
    assert {p.name: p.read_bytes() for p in job.iterdir() if p.is_file() and p.name != ".lock"} == before

    elsewhere = run_cli(["run", *[a.replace("duration=1.0", "duration=2.0") for a in TINY], "name=ow2"], tmp_path)
    assert elsewhere.returncode == 0, elsewhere.stderr
    assert load_result(job / "result.json")["config"]["duration"] == 1.0


# -- killed workers ------------------------------------------------------------------------
@pytest.mark.parametrize("retries", [0, 1])
def test_sigkill_of_a_job_loses_that_job_only(tmp_path, retries):
    args = ["-m", "seed=0,1,2,3", *KILLABLE, "name=kill", f"runner.retries={retries}"]
    proc = _start(args, tmp_path)
    root = tmp_path / "outputs" / "kill"
    try:
        victim, info = _wait_for_holder(root, "job_pid")
        _wait_for_iteration(victim)  # mid-tuning
        os.kill(info["job_pid"], signal.SIGKILL)
        out, err = proc.communicate(timeout=180)
    finally:
        proc.kill()
    results = {d: load_result(d / "result.json") for d in job_dirs(root)}
    assert len(results) == 4
    assert all(r["status"] == "ok" for d, r in results.items() if d != victim), err
    killed = results[victim]
    if retries:
        assert proc.returncode == 0, err
        assert killed["status"] == "ok" and killed["attempts"] == 2
        assert "SIGKILL" in killed["attempt_errors"][0]
        assert "4 ok, 0 failed" in out and f"retried: {victim.relative_to(tmp_path)}" in out
    else:
        assert proc.returncode == 1
        assert killed["status"] == "failed" and killed["signal"] == "SIGKILL"
        assert "SIGKILL" in killed["error"] and "out-of-memory" in killed["error"]
        # what it had done before the signal
        assert 0 < killed["evaluations"] < 10 * 200
        assert len(killed["history"]) == killed["evaluations"] // 10
        assert not (victim / "trajectory.parquet").exists() and not (victim / "recording.rrd").exists()
        assert "3 ok, 1 failed, 0 missing" in err and "SIGKILL" in err and "sweep incomplete" in err
        assert "Traceback" not in err
        # the rerun computes the killed job only
        rerun = run_cli(["run", *args], tmp_path)
        assert rerun.returncode == 0, rerun.stderr
        assert "(3 up to date, skipped; 1 to run)" in rerun.stdout


def test_a_dead_worker_process_relaunches_the_unfinished_jobs(tmp_path):
    args = ["-m", "seed=0,1,2,3", *SLOWER, "name=worker"]
    proc = _start(args, tmp_path)
    root = tmp_path / "outputs" / "worker"
    try:
        _, info = _wait_for_holder(root, "job_pid")
        os.kill(info["pid"], signal.SIGKILL)  # the loky worker, not the job's child
        out, err = proc.communicate(timeout=180)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "a worker process died" in err and "launching again" in err
    assert "4 ok, 0 failed, 0 missing" in out
    assert all(load_result(d / "result.json")["status"] == "ok" for d in job_dirs(root))


def test_a_killed_launcher_takes_its_workers_and_jobs_with_it(tmp_path):
    proc = _start(["-m", "seed=0,1,2,3", *SLOWER, "name=orphans"], tmp_path)
    root = tmp_path / "outputs" / "orphans"
    try:
        _, info = _wait_for_holder(root, "job_pid")
        os.kill(proc.pid, signal.SIGKILL)  # the launcher alone, as an OOM kill of it would
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and (_alive(info["pid"]) or _alive(info["job_pid"])):
            time.sleep(0.1)
        assert not _alive(info["pid"]), "the worker outlived its launcher"
        assert not _alive(info["job_pid"]), "the job outlived its worker"
    finally:
        for pid in (info.get("pid"), info.get("job_pid")):
            if pid and _alive(pid):
                os.kill(pid, signal.SIGKILL)


# -- concurrent sweeps ---------------------------------------------------------------------
def test_a_second_sweep_on_a_busy_folder_exits_with_a_message_and_the_first_finishes(tmp_path):
    # jobs of several seconds, so that the first sweep is still at work when the second one
    # has started and planned, on a busy machine too
    args = ["-m", "seed=range(0,4)", "particles=20", "iterations=120", "duration=2.0", "name=cc"]
    first = _start(args, tmp_path)
    root = tmp_path / "outputs" / "cc"
    try:
        _wait_for_holder(root, "job_pid")
        second = run_cli(["run", *args], tmp_path)
        assert second.returncode == 1
        assert "in use by another sweep" in second.stderr and f"pid {first.pid}" in second.stderr
        assert "runner.lock_wait" in second.stderr and "Traceback" not in second.stderr
        waiting = _start([*args, "runner.lock_wait=120"], tmp_path)
        out, err = first.communicate(timeout=180)
        assert first.returncode == 0, err
        assert "4 ok, 0 failed, 0 missing" in out
        w_out, w_err = waiting.communicate(timeout=180)
        assert waiting.returncode == 0, w_err
        assert "(4 up to date, skipped; 0 to run)" in w_out
    finally:
        first.kill()
    assert len(_ok_results(root)) == 4


# -- storage -------------------------------------------------------------------------------
def _file_size_limit(limit: int):
    def apply() -> None:  # Python ignores SIGXFSZ, so a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_a_write_that_fails_ends_the_sweep_with_a_message_and_keeps_finished_jobs(tmp_path):
    ok = run_cli(["run", "-m", "seed=0", *TINY, "name=disk"], tmp_path)
    assert ok.returncode == 0, ok.stderr
    root = tmp_path / "outputs" / "disk"
    (kept,) = job_dirs(root)
    kept_bytes = (kept / "result.json").read_bytes()
    # The parquet and the recording of a job are larger than 50 kB: every new job fails to write.
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pipeline", "run", "-m", "seed=range(0,12)", *TINY, "name=disk"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=180,
                          preexec_fn=_file_size_limit(50_000))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert time.monotonic() - started < 60
    assert "cannot write" in proc.stderr and "File too large" in proc.stderr
    assert "sweep stopped" in proc.stderr and "rerun the same command to resume" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert (kept / "result.json").read_bytes() == kept_bytes
    for d in root.iterdir():
        if d.is_dir():
            assert not list(d.glob(".*.tmp")), list(d.glob(".*.tmp"))
            for name in ("trajectory.parquet", "recording.rrd"):
                if (d / name).exists() and d != kept:
                    # a file that is there was written whole (the limit stops any larger one)
                    assert (d / name).stat().st_size < 50_000
    assert len(_ok_results(root)) < 12


@pytest.mark.skipif(os.geteuid() != 0 or not Path("/bin/mount").exists(), reason="mounting a tmpfs needs root")
def test_a_full_disk_ends_the_sweep_within_seconds(tmp_path):
    disk = tmp_path / "small"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(disk)]).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        started = time.monotonic()
        proc = run_cli(["run", "-m", "seed=range(0,20)", "particles=3", "iterations=2",
                        f"hydra.sweep.dir={disk}/s"], tmp_path, timeout=120)
        assert proc.returncode == 1, proc.stdout + proc.stderr
        assert time.monotonic() - started < 60
        assert "sweep stopped" in proc.stderr or "cannot write" in proc.stderr
        assert "Traceback" not in proc.stderr
        for result in (disk / "s").glob("*/result.json"):
            assert load_result(result) is not None  # whole, never truncated
        assert not list((disk / "s").glob("*/.*.tmp"))
    finally:
        subprocess.run(["umount", "-l", str(disk)])


# -- resume validates what it skips --------------------------------------------------------
_LATE_STOPS = """
import os, signal, time
from pathlib import Path
from pipeline import __main__ as cli, sweep

def stop_request():
    os.kill(os.getpid(), signal.SIGUSR1)  # what a worker whose job cannot write sends
    time.sleep(1)

def launch(*args):  # the first job to hit the full disk stops the sweep
    stop_request()

def clean_stale(*args, **kwargs):  # meanwhile a second one hits it too
    stop_request()

cli._run_app, cli.clean_stale = launch, clean_stale
status = cli._launch_rounds(None, "run", [], sweep.Plan("run", False, (), Path(".")))
stop_request()  # and a third one, after the launch
print(status)
"""


def test_stop_requests_during_and_after_a_stopped_sweep_do_not_end_the_launcher(tmp_path):
    # on a full disk each running job asks the launcher to stop the sweep: a request that comes
    # while it stops, or after, must neither turn the stop into an interrupt (130) nor kill the
    # launcher by SIGUSR1's default action (status -10, and no summary)
    proc = subprocess.run([sys.executable, "-c", _LATE_STOPS], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["1"]
    assert "error: sweep stopped:" in proc.stderr


def test_resume_recomputes_jobs_with_damaged_artefacts(tmp_path):
    args = ["-m", "seed=0,1,2", *TINY, "name=damaged"]
    assert run_cli(["run", *args], tmp_path).returncode == 0
    truncated, flipped, intact = job_dirs(tmp_path / "outputs" / "damaged")
    rrd = truncated / "recording.rrd"
    rrd.write_bytes(rrd.read_bytes()[: rrd.stat().st_size // 2])
    parquet = flipped / "trajectory.parquet"
    data = bytearray(parquet.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, other content
    parquet.write_bytes(bytes(data))
    again = run_cli(["run", *args], tmp_path)
    assert again.returncode == 0, again.stderr
    assert "3 ok, 0 failed, 0 missing" in again.stdout
    assert "2 computed" in again.stdout
    for d in (truncated, flipped, intact):
        result = load_result(d / "result.json")
        assert result["files"]["recording.rrd"]["bytes"] == (d / "recording.rrd").stat().st_size
    from pipeline.results import file_record

    assert file_record(parquet)["sha256"] == load_result(flipped / "result.json")["files"]["trajectory.parquet"]["sha256"]


# -- bad input -----------------------------------------------------------------------------
BAD = [
    (["+partcles=3"], ["partcles is not a config key", "particles"]),
    (["gains=[1,2,3,4]"], ["gains is only for", "evaluate"]),
    (["name=.."], ["name must be a plain folder name", "'..'"]),
    (["name=a/b"], ["name must be a plain folder name"]),
    (["-m", "seed=0,1", "hydra.launcher.n_jobs=0"], ["hydra.launcher.n_jobs must be an integer >= 1", "got 0"]),
    (["algo=gsa", "particles=50000"], ["memory", "particles=50000", "runner.max_memory_gb"]),
    (["duration=1e5"], ["would run for about", "runner.max_job_hours"]),
    (["controller.sample_time=1e-9"], ["would run for about", "controller.sample_time=1e-09"]),
    (["runner.retries=-1"], ["runner.retries must be an integer >= 0"]),
]


@pytest.mark.parametrize(("args", "needles"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_input_is_refused_up_front(tmp_path, args, needles):
    proc = run_cli(["run", *args], tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    for needle in needles:
        assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "outputs").exists()


def test_limits_can_be_lifted(tmp_path, monkeypatch):
    from pipeline import sweep as planner

    monkeypatch.chdir(tmp_path)
    with pytest.raises(planner.PlanError, match="beyond runner.max_job_hours=0.0001"):
        planner.plan("run", ["runner.max_job_hours=0.0001"])
    assert len(planner.plan("run", ["runner.max_job_hours=1"]).jobs) == 1
    with pytest.raises(planner.PlanError, match="runner.max_memory_gb=0.1"):
        planner.plan("run", ["runner.max_memory_gb=0.1"])
    assert len(planner.plan("run", ["duration=1e5", "runner.check_limits=false"]).jobs) == 1
    assert not (tmp_path / "outputs").exists()


# -- failed jobs record what happened ------------------------------------------------------
def test_a_step_limit_is_reported_as_such_with_what_was_done(tmp_path):
    ok = run_cli(["run", *TINY, "name=steps"], tmp_path)
    assert ok.returncode == 0
    (job,) = job_dirs(tmp_path / "outputs" / "steps")
    assert (job / "recording.rrd").exists()
    proc = run_cli(["run", *TINY, "name=steps", "solver.max_steps=1", "force=true"], tmp_path)
    assert proc.returncode == 1
    result = load_result(job / "result.json")
    assert result["status"] == "failed"
    assert "step limit 6" in result["error"] and "solver.max_steps" in result["error"]
    assert result["evaluations"] == 6 and result["diverged_evaluations"] == 6
    assert result["solver_status"] == {"step limit": 6}
    assert result["history"] == [None, None]
    # the previous run's artefacts do not stay beside the failed result
    assert not (job / "recording.rrd").exists() and not (job / "trajectory.parquet").exists()
    assert "step limit" in proc.stderr


def test_ctrl_c_records_nothing_for_the_interrupted_jobs(tmp_path):
    proc = _start(["-m", "seed=0,1,2,3", *SLOWER, "name=intr"], tmp_path, start_new_session=True)
    root = tmp_path / "outputs" / "intr"
    try:
        _wait_for_holder(root, "job_pid")
        time.sleep(0.3)
        os.killpg(proc.pid, signal.SIGINT)  # what the terminal sends to its foreground group
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "rerun the same command to resume" in err
    for d in job_dirs(root):
        result = load_result(d / "result.json")
        assert result["status"] == "ok", result.get("error")  # never "failed: SystemError"
    again = run_cli(["run", "-m", "seed=0,1,2,3", *SLOWER, "name=intr"], tmp_path)
    assert again.returncode == 0 and "4 ok, 0 failed, 0 missing" in again.stdout


def test_evaluate_of_a_diverging_run_exits_1_with_standard_json(tmp_path):
    proc = run_cli(["evaluate", "gains=[1,1,1,1]", "disturbance=1e9", "duration=0.5"], tmp_path)
    assert proc.returncode == 1
    last = proc.stdout.strip().splitlines()[-1]

    def no_constants(name: str) -> float:
        raise AssertionError(f"non-standard JSON constant {name}")

    metrics = json.loads(last, parse_constant=no_constants)
    assert metrics["status"] == "diverged" and metrics["sse"] is None
    assert "did not finish" in proc.stderr


def test_tables_into_a_folder_that_cannot_be_written_gives_a_message(tmp_path, monkeypatch, fake_sweep, capsys):
    import errno

    from pipeline import __main__ as cli
    from pipeline import tables

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "ro" / "results.csv"))

    monkeypatch.setattr(tables, "atomic_write_text", refuse)
    monkeypatch.setattr(tables, "atomic_path", refuse)
    assert cli.main(["tables", str(fake_sweep.root), "--out", str(tmp_path / "ro")]) == 1
    err = capsys.readouterr().err
    assert "cannot write" in err and "Permission denied" in err and "permissions" in err


@pytest.mark.parametrize("command", ["run", "tables", "figures", "report"])
def test_an_output_folder_that_cannot_be_created_gives_a_message(tmp_path, fake_sweep, command):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    if command == "run":
        args = ["run", *TINY, f"hydra.run.dir={blocker}/job"]
    else:
        args = [command, str(fake_sweep.root), "--out", str(blocker / "out")]
    proc = run_cli(args, tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "cannot write" in proc.stderr or "cannot create" in proc.stderr, proc.stderr
    assert ("Not a directory" in proc.stderr or "File exists" in proc.stderr) and "Traceback" not in proc.stderr


def test_isolation_reports_signal_exit_status_and_messages():
    from pipeline import isolation

    def killed(send):
        send({"kind": "progress", "nfev": 5})
        os.kill(os.getpid(), signal.SIGKILL)
        return 0

    outcome = isolation.run_forked(killed)
    assert outcome.signal == signal.SIGKILL and outcome.exit_code is None
    assert outcome.last("progress") == {"kind": "progress", "nfev": 5}
    assert outcome.max_rss_bytes > 0
    assert isolation.run_forked(lambda send: 3).exit_code == 3
    assert math.isclose(isolation.run_forked(lambda send: 0).exit_code, 0)
