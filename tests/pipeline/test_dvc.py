"""DVC on a fresh clone of the repository: what a new user sees without running anything,
and an experiment on the tiny `smoke` stage with `dvc exp run -S`."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("outputs/grid", "outputs/disturbances", "outputs/fair", "outputs/robustness", "outputs/baselines",
         "outputs/smoke/jobs")

pytestmark = pytest.mark.skipif(shutil.which("dvc") is None or not (ROOT / ".git").exists(),
                                reason="needs the dvc command and a git checkout")


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("EHA_SWEEP", "HYDRA_"))}
    # the stage commands' `python` is this interpreter (the project's environment)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env |= {"GIT_AUTHOR_NAME": "test", "GIT_AUTHOR_EMAIL": "test@example.org",
            "GIT_COMMITTER_NAME": "test", "GIT_COMMITTER_EMAIL": "test@example.org"}
    return env


def _dvc(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["dvc", *args], cwd=cwd, env=_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    where = tmp_path_factory.mktemp("clone") / "repo"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(where)], check=True, env=_env())
    return where


def test_a_fresh_clone_shows_metrics_plots_tables_and_report(clone):
    metrics = _dvc(["metrics", "show", "--json"], clone)
    assert metrics.returncode == 0, metrics.stderr
    shown = json.loads(metrics.stdout)
    data = next(iter(shown.values()))["data"]["outputs/metrics.json"]["data"]
    assert set(data["table3_median_sse"]) >= {"msmc_psogsa", "csmc_pso"}
    assert "failed to load" not in metrics.stdout + metrics.stderr

    plots = _dvc(["plots", "show", "-o", "plots_html"], clone)
    assert plots.returncode == 0, plots.stderr
    html = (clone / "plots_html" / "index.html").read_text()
    assert "Convergence at 25 particles x 50 iterations" in html

    assert (clone / "outputs" / "report" / "report.md").stat().st_size > 1000
    assert "MSMC" in (clone / "outputs" / "tables" / "table3.md").read_text()

    status = _dvc(["status", "--json"], clone)
    assert status.returncode == 0, status.stderr
    missing = set()
    for stage, changes in json.loads(status.stdout).items():
        for change in changes:
            assert isinstance(change, dict) and set(change) <= {"changed outs", "changed deps"}, (stage, change)
            missing |= {out for out, what in change.get("changed outs", {}).items() if what == "not in cache"}
            assert set(change.get("changed outs", {})) <= set(HEAVY), (stage, change)
            assert set(change.get("changed deps", {})) <= set(HEAVY), (stage, change)
    assert missing and missing <= set(HEAVY)

    # the stages whose inputs a clone lacks are frozen (dvc.yaml): a plain dry run goes through
    dry = _dvc(["repro", "--dry"], clone)
    assert dry.returncode == 0, dry.stdout + dry.stderr
    assert "failed to reproduce" not in dry.stdout + dry.stderr


@pytest.mark.slow
def test_dvc_exp_run_on_the_smoke_stage_shows_the_changed_parameter_and_metric(clone):
    run = _dvc(["exp", "run", "smoke", "-S", "smoke.duration=0.4", "--name", "short"], clone, timeout=600)
    assert run.returncode == 0, run.stdout + run.stderr
    shown = _dvc(["exp", "show", "--json"], clone)
    assert shown.returncode == 0, shown.stderr
    text = shown.stdout
    assert '"short"' in text
    exps = json.loads(text)

    def walk(node):
        if isinstance(node, dict):
            yield node
            for v in node.values():
                yield from walk(v)
        elif isinstance(node, list):
            for v in node:
                yield from walk(v)

    short = next(n for n in walk(exps) if n.get("name") == "short")
    params = json.dumps(short)
    assert '"duration": 0.4' in params
    assert "table3_median_sse" in params
    diff = _dvc(["params", "diff", "HEAD", "short", "--json"], clone)
    assert diff.returncode == 0 and "smoke.duration" in diff.stdout, diff.stdout + diff.stderr


FROZEN = ("grid", "disturbances", "fair", "robustness", "baselines", "tables", "figures", "report")


def _readme_rebuild_recipe() -> str:
    """The README's command that unfreezes the stages and reproduces them."""
    readme = (ROOT / "README.md").read_text()
    (line,) = [line for line in readme.splitlines() if "frozen: true/d" in line and line.endswith("&& dvc repro")]
    return line


def test_the_readmes_rebuild_recipe_unfreezes_every_frozen_stage(tmp_path):
    # dvc unfreeze refuses templated stages ("cannot dump a parametrized stage"); the recipe
    # edits dvc.yaml instead. Its first half, on a clone; then dvc would run the sweeps.
    where = tmp_path / "repo"
    subprocess.run(["git", "clone", "--quiet", str(ROOT), str(where)], check=True, env=_env())
    before = _dvc(["repro", "--dry", *FROZEN[:5]], where)
    assert before.returncode == 0 and "Running stage" not in before.stdout, before.stdout + before.stderr

    unfreeze = _readme_rebuild_recipe().removesuffix("&& dvc repro").strip()
    subprocess.run(["bash", "-c", unfreeze], cwd=where, check=True, env=_env())
    assert "frozen: true" not in "".join(line.split("#")[0] for line in (where / "dvc.yaml").open())
    stages = _dvc(["stage", "list", "--name-only"], where)
    assert stages.returncode == 0 and set(FROZEN) <= set(stages.stdout.split()), stages.stdout + stages.stderr
    after = _dvc(["repro", "--dry", *FROZEN[:5]], where)
    assert after.returncode == 0, after.stdout + after.stderr
    assert {f"Running stage '{name}'" for name in FROZEN[:5]} <= set(after.stdout.replace(":", "").splitlines())
