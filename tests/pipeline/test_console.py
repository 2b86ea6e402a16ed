"""The console through the real CLI (subprocesses): a sweep prints a few progress lines (a bar on
a terminal) and its summary, the jobs' INFO lines go to their job.log (``-v`` shows them), every
command has ``--help``, usage errors exit 2, ``eha-tune`` is the same program, and bash tab
completion lists config keys and group choices."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import time
import types
from pathlib import Path

import pytest

from pipeline import progress, sweep

SWEEP = ["-m", "controller=msmc,csmc", "algo=pso,gsa,psogsa", "particles=3", "iterations=2",
         "duration=1.0", "name=console"]
N_JOBS = 6
NOISE = ("iteration 1/2", "iteration 2/2", "[HYDRA]", "#0 :", "#5 :", "[Parallel(", "Joblib.Parallel",
         "Launching jobs", "[pipeline.job][INFO]")


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in (sweep.PLAN_ENV, "HYDRA_FULL_ERROR", "COMP_LINE",
                                                              "COMP_POINT")}


def run_cli(args: list[str], cwd: Path, timeout: float = 240, env: dict | None = None,
            program: list[str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*(program or [sys.executable, "-m", "pipeline"]), *args], cwd=cwd,
                          env={**_env(), **(env or {})}, capture_output=True, text=True, timeout=timeout)


def console_lines(proc: subprocess.CompletedProcess) -> list[str]:
    return [line for line in (proc.stdout + proc.stderr).splitlines() if line.strip()]


@pytest.fixture(scope="module")
def quiet(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    cwd = tmp_path_factory.mktemp("console")
    proc = run_cli(["run", *SWEEP], cwd)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc, cwd


# -- a sweep's console -------------------------------------------------------------------
def test_a_sweep_prints_progress_and_summary_only(quiet):
    proc, _ = quiet
    lines = console_lines(proc)
    assert len(lines) <= 20, lines
    for noise in NOISE:
        assert not [line for line in lines if noise in line], (noise, lines)
    assert proc.stdout.splitlines()[0] == f"pipeline run: {N_JOBS} jobs in outputs/console (0 up to date, skipped; {N_JOBS} to run)"
    assert f"{N_JOBS} jobs in outputs/console: {N_JOBS} ok, 0 failed, 0 missing" in proc.stdout
    progress_lines = [line for line in proc.stderr.splitlines() if line.startswith("sweep progress: ")]
    assert progress_lines and progress_lines[-1].startswith(f"sweep progress: {N_JOBS}/{N_JOBS} jobs done")
    # every line before the last has the estimate of the time left (the jobs take seconds
    # each, so the 1 s poll sees them finish at different times)
    assert all("ETA" in line and "elapsed" in line for line in progress_lines[:-1]), progress_lines
    assert any("ETA" in line for line in progress_lines), progress_lines


def test_each_job_logs_its_iterations_in_job_log(quiet):
    _, cwd = quiet
    folders = sorted(p.parent for p in (cwd / "outputs" / "console").glob("*/result.json"))
    assert len(folders) == N_JOBS
    for folder in folders:
        assert not (folder / "__main__.log").exists()
        log = (folder / "job.log").read_text()
        assert "iteration 1/2: best SSE" in log and "iteration 2/2: best SSE" in log, folder
        assert f"ok: {folder}" in log or "ok: " in log


def test_verbose_shows_the_iteration_and_launch_lines(tmp_path):
    # the flags after the overrides (Hydra's parser takes the overrides as one run of words)
    proc = run_cli(["run", "algo=pso,gsa", "particles=3", "iterations=2", "duration=1.0", "name=loud", "-m", "-v"],
                   tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout + proc.stderr
    assert "pso iteration 1/2: best SSE" in text and "gsa iteration 2/2: best SSE" in text
    assert "#0 : algo=pso" in text and "#1 : algo=gsa" in text
    assert "2 jobs in outputs/loud: 2 ok, 0 failed, 0 missing" in proc.stdout
    # -v is a flag of ours, not an override: the job is the same as without it
    assert (tmp_path / "outputs" / "loud" / "msmc_pso-paper_i3_t2_F10500.0_s0" / "job.log").is_file()


def test_errors_of_a_job_reach_the_console(tmp_path):
    proc = run_cli(["run", "particles=3", "iterations=2", "duration=1.0", "name=broken", "solver.max_steps=1"],
                   tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "[ERROR] - job failed" in proc.stderr and "solver.max_steps" in proc.stderr
    assert "sweep incomplete" in proc.stderr
    assert "iteration 1/2" not in proc.stdout + proc.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="pseudo-terminal of Linux")
def test_on_a_terminal_the_sweep_shows_one_bar(tmp_path):
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "run", "-m", "algo=pso,gsa,psogsa", "particles=3",
                             "iterations=2", "duration=1.0", "name=tty"], cwd=tmp_path, env=_env(),
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # EIO: the other side closed
            break
        if not chunk:
            break
        chunks.append(chunk)
    out = proc.stdout.read().decode()
    assert proc.wait(timeout=120) == 0
    os.close(master)
    bar = b"".join(chunks).decode(errors="replace")
    assert "sweep: 100%" in bar and "3/3 [" in bar and ("job/s" in bar or "s/job" in bar), bar
    assert "sweep progress:" not in bar and "iteration" not in bar, bar
    assert "3 jobs in outputs/tty: 3 ok, 0 failed, 0 missing" in out


# -- plain progress lines: how many --------------------------------------------------------
def _fake_plan(n: int, root: Path) -> sweep.Plan:
    jobs = tuple(sweep.PlannedJob((f"seed={i}",), root / f"job{i}", "hash", False) for i in range(n))
    return sweep.Plan("run", True, jobs, root)


@pytest.mark.parametrize(("n", "seconds_per_job", "at_most"), [(150, 0.5, 20), (150, 60.0, 80), (6, 2.0, 7),
                                                              (1500, 5.0, 120)])
def test_plain_lines_at_each_tenth_and_at_most_every_10_s(monkeypatch, tmp_path, n, seconds_per_job, at_most):
    clock, state = [1000.0], [(0, 0)]
    monkeypatch.setattr(progress, "time", types.SimpleNamespace(perf_counter=lambda: clock[0], time=time.time))
    monkeypatch.setattr(progress, "count_done", lambda jobs, since, states=None: state[0])
    out = io.StringIO()
    monitor = progress.ProgressMonitor(_fake_plan(n, tmp_path), stream=out, interval=3600.0, bar=False)
    with monitor:
        printed_at = [clock[0]]
        for k in range(1, n + 1):
            clock[0] += seconds_per_job
            state[0] = (k, k // 50)
            before = out.getvalue().count("\n")
            monitor._report()
            if out.getvalue().count("\n") > before:
                # a line either at a new tenth of the jobs or 10 s after the last one
                tenth = k * 10 // n > (k - 1) * 10 // n
                assert tenth or clock[0] - printed_at[-1] >= 10.0, (k, out.getvalue())
                printed_at.append(clock[0])
    lines = out.getvalue().splitlines()
    assert len(lines) <= at_most, (len(lines), lines[:5])
    failed = f" ({n // 50} failed)" if n // 50 else ""
    assert lines[-1].startswith(f"sweep progress: {n}/{n} jobs done{failed}, ")
    assert all("ETA" in line for line in lines[:-1])
    if n >= 10:
        assert all(f"sweep progress: {k}/{n} jobs" in out.getvalue() for k in range(n // 10, n + 1, n // 10))


def test_format_progress():
    assert progress.format_progress(3, 1, 10, 12.0, computed=3) == \
        "sweep progress: 3/10 jobs done (1 failed), 4.0 s/job, elapsed 12.0 s, ETA 28.0 s"
    assert progress.format_progress(10, 0, 10, 125.0, computed=10) == \
        "sweep progress: 10/10 jobs done, 12.5 s/job, elapsed 2m05s"
    assert progress.format_progress(40, 0, 50, 8.0, computed=40) == \
        "sweep progress: 40/50 jobs done, 5.00 jobs/s, elapsed 8.0 s, ETA 2.0 s"
    assert progress.format_progress(5, 0, 50, 3.0, computed=0).endswith("ETA unknown")
    assert progress.format_duration(7322) == "2h02m"


# -- --help and usage errors -----------------------------------------------------------------
@pytest.mark.parametrize("command", ["tables", "figures", "report"])
def test_every_command_has_help(tmp_path, command):
    proc = run_cli([command, "--help"], tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith(f"usage: python -m pipeline {command}") and "--out" in proc.stdout
    assert "does not exist" not in proc.stdout + proc.stderr


@pytest.mark.parametrize("args", [["tables", "outputs/x", "--bogus"], ["figures", "--out"], ["tables"],
                                  ["report", "--fair"], ["nonsense"], []])
def test_usage_errors_exit_2(tmp_path, args):
    proc = run_cli(args, tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "usage:" in proc.stderr and "Traceback" not in proc.stderr


def test_tables_options_in_any_order(tmp_path):
    proc = run_cli(["tables", "--out", "t", "a", "--metrics", "m.json", "b"], tmp_path)
    # both folders reach tables (which then finds they do not exist: status 2, its message)
    assert proc.returncode == 2 and "usage:" not in proc.stderr, proc.stdout + proc.stderr
    assert "does not exist: a, b" in proc.stderr


def test_top_level_help_and_run_help(tmp_path):
    proc = run_cli(["--help"], tmp_path)
    assert proc.returncode == 0 and "-v, --verbose" in proc.stdout and "-sc install=bash" in proc.stdout
    proc = run_cli(["run", "--help"], tmp_path)
    assert proc.returncode == 0 and "== Configuration groups ==" in proc.stdout and "-v:" in proc.stdout


def test_eha_tune_is_the_same_program(tmp_path):
    exe = shutil.which("eha-tune")
    if exe is None:
        pytest.skip("eha-tune is not on PATH (pip install -e . installs it)")
    proc = run_cli(["--help"], tmp_path, program=[exe])
    assert proc.returncode == 0 and proc.stdout.startswith("usage: eha-tune COMMAND")
    proc = run_cli(["tables", "--help"], tmp_path, program=[exe])
    assert proc.returncode == 0 and proc.stdout.startswith("usage: eha-tune tables")
    proc = run_cli(["run", "--help"], tmp_path, program=[exe])  # Hydra finds conf/ from the script too
    assert proc.returncode == 0 and "== Configuration groups ==" in proc.stdout, proc.stderr


# -- tab completion --------------------------------------------------------------------------
def _query(line: str, tmp_path: Path, command: str = "run") -> set[str]:
    proc = run_cli([command, "-sc", "query=bash"], tmp_path, env={"COMP_LINE": line, "COMP_POINT": str(len(line))})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return set(proc.stdout.split())


def test_completion_query_lists_keys_and_choices(tmp_path):
    assert {"algo=pso", "algo=gsa", "algo=psogsa"} <= _query("python -m pipeline run algo=", tmp_path)
    assert not [w for w in _query("python -m pipeline run algo=", tmp_path) if "base_" in w]
    assert _query("python -m pipeline run -m -v part", tmp_path) == {"particles="}
    keys = _query("eha-tune run ", tmp_path)
    assert {"particles=", "iterations=", "seed=", "controller=", "algo="} <= keys
    assert "controller=csmc" in _query("eha-tune evaluate controller=", tmp_path, "evaluate")


@pytest.mark.skipif(shutil.which("bash") is None, reason="needs bash")
def test_installed_bash_completion_completes(tmp_path):
    script = run_cli(["run", "-sc", "install=bash"], tmp_path)
    assert script.returncode == 0, script.stderr
    # what bash does on <TAB>: set COMP_* and call the registered function
    probe = script.stdout + r'''
t() {
  COMP_LINE="$1"; COMP_POINT=${#1}; read -ra COMP_WORDS <<< "$1"
  [[ "$1" == *" " ]] && COMP_WORDS+=(""); COMP_CWORD=$((${#COMP_WORDS[@]} - 1))
  COMPREPLY=(); _eha_tune_completion; echo "${COMPREPLY[*]}"
}
complete -p python eha-tune
t "python -m pipeline r"
t "python -m pipeline run algo=ps"
t "python -m pipeline run -m particles=3 contr"
t "eha-tune run budget="
t "python -m pipeline tables --o"
t "python other.py "
'''
    proc = subprocess.run(["bash", "-c", probe], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert "-F _eha_tune_completion python" in out[0] and "-F _eha_tune_completion eha-tune" in out[1]
    assert out[2:] == ["run report record", "algo=pso algo=psogsa", "controller. controller=",
                       "budget=i15_t30 budget=i25_t50 budget=i5_t10", "--out", ""], out
    uninstall = run_cli(["run", "-sc", "uninstall=bash"], tmp_path)
    assert uninstall.returncode == 0 and "complete -r" in uninstall.stdout
    assert run_cli(["run", "-sc", "install=fish"], tmp_path).returncode == 2
