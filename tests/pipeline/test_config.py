"""Config composition, validation messages, config hashes and result trust, in process (fast)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

import eha
from pipeline import progress, sweep
from pipeline.config import _NEUTRAL, SolverConf, config_hash, register_schemas
from pipeline.io import clean_stale_temps
from pipeline.results import is_up_to_date, load_result


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    # Hydra's run/sweep dirs are relative: plan() must not create anything anyway.
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize(
    ("overrides", "needles"),
    [
        (["algo=foo"], ["algo must be one of", "'gsa'", "'pso'", "'psogsa'", "'foo'"]),
        (["controller=foo"], ["controller must be one of", "'csmc'", "'msmc'"]),
        (["particles=0"], ["particles", ">= 1", "0"]),
        (["iterations=-3"], ["iterations", ">= 1"]),
        (["particles=abc"], ["particles must be an integer", "'abc'"]),
        (["disturbance=heavy"], ["disturbance must be a number", "'heavy'"]),
        (["controller.bounds.c1=[10,1]"], ["controller.bounds.c1", "lower bound 10.0", "upper bound 1.0"]),
        (["controller.bounds.Q=[0,abc]"], ["controller.bounds.Q[1] must be a number"]),
        (["algo=pso", "algo.options.G0=1"], ["algo.options.G0 is not a config key", "w_start", "velocity_clamp"]),
        (["partciles=5"], ["partciles is not a config key", "particles"]),
        (["force=maybe"], ["force must be true or false"]),
        (["duration=-1"], ["duration", "> 0"]),
        (["hydra/launcher=nope"], ["hydra/launcher must be one of", "submitit_local", "basic"]),
    ],
)
def test_bad_overrides_name_key_and_choices(overrides, needles, tmp_path):
    with pytest.raises(sweep.PlanError) as info:
        sweep.plan("run", ["-m", "algo=pso,gsa", *overrides] if "algo=" not in " ".join(overrides)
                   else ["-m", "seed=0,1", *overrides])
    message = str(info.value)
    for needle in needles:
        assert needle in message, message
    assert "Traceback" not in message and "Config search path" not in message
    assert not (tmp_path / "outputs").exists()


def test_sweep_values_without_multirun_are_refused():
    with pytest.raises(sweep.PlanError, match="need -m"):
        sweep.plan("run", ["algo=pso,gsa"])


def test_plan_lists_every_job_with_distinct_folders():
    p = sweep.plan("run", ["-m", "algo=pso,gsa,psogsa", "controller=msmc,csmc", "particles=3", "name=t"])
    assert p.multirun and len(p.jobs) == 6 and p.root == Path("outputs/t")
    names = sorted(job.job_dir.name for job in p.jobs)
    assert names[0] == "csmc_gsa-paper_i3_t50_F10500.0_s0"
    assert all(job.job_dir.parent == p.root for job in p.jobs)
    assert len({job.config_hash for job in p.jobs}) == 6
    assert p.skipped == 0


def test_experiment_presets_expand():
    p = sweep.plan("run", ["experiment=table2", "seed=0"])
    assert p.multirun and len(p.jobs) == 2 * 3 * 3


def _cfg(*overrides):
    return sweep._compose("config", list(overrides))


def test_config_hash_depends_on_results_not_bookkeeping():
    base = config_hash(_cfg())
    assert base == config_hash(_cfg())
    assert config_hash(_cfg("force=true")) == base
    assert config_hash(_cfg("name=other")) == base
    assert config_hash(_cfg("hydra.launcher.n_jobs=1")) == base
    assert config_hash(_cfg("duration=2.0")) != base
    assert config_hash(_cfg("seed=1")) != base
    assert config_hash(_cfg("controller.bounds.K=[0,10]")) != base
    assert config_hash(_cfg("algo.options.alpha=3")) != base
    # A preset that sets particles/iterations hashes like the explicit keys.
    assert config_hash(_cfg("budget=i5_t10")) == config_hash(_cfg("particles=5", "iterations=10"))
    # solver.method's default is left out of the hash, its other choices are not
    assert config_hash(_cfg("solver.method=expm")) == base
    auto, rodas = config_hash(_cfg("solver.method=auto")), config_hash(_cfg("solver.method=rodas"))
    assert len({base, auto, rodas, config_hash(_cfg("solver.explicit_rtol=1e-7"))}) == 4


def test_the_configs_solver_defaults_are_the_simulators():
    # the schema's defaults are written out beside eha's: a job run from the command line must
    # integrate as eha.simulate does by default (0.3.0 and 0.4.0 changed solver.method in both places)
    ours = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
            for f in dataclasses.fields(SolverConf)}
    theirs = dataclasses.asdict(eha.SolverSettings())
    assert {k: tuple(v) if isinstance(v, list) else v for k, v in ours.items()} == {k: theirs[k] for k in ours}
    assert _NEUTRAL[("solver", "method")] == eha.SolverSettings.method


def test_a_bad_solver_method_is_named_with_its_choices():
    with pytest.raises(sweep.PlanError, match=r"solver.method must be one of rodas, auto, expm, got 'dop853'"):
        sweep.plan("run", ["solver.method=dop853"])


def test_evaluate_gains_are_checked():
    for gains, needle in (("[1,2,3]", "gains must be 4 finite numbers"),
                          ("[1,2,3,nan]", "gains must be 4 finite numbers"),
                          ("[1,2,3,x]", "gains[3] must be a number")):
        with pytest.raises(sweep.PlanError) as info:
            sweep.plan("evaluate", [f"gains={gains}"])
        assert needle in str(info.value)
    with pytest.raises(sweep.PlanError, match="gains is required"):
        sweep.plan("evaluate", [])


def _write_result(job_dir: Path, digest: str, status: str = "ok", **extra) -> Path:
    job_dir.mkdir(parents=True, exist_ok=True)
    from pipeline.results import ARTEFACT_FORMAT, JOB_FILES, REQUIRED_KEYS

    data = ({key: None for key in REQUIRED_KEYS}
            | {"config_hash": digest, "status": status, "artefact_format": ARTEFACT_FORMAT} | extra)
    for name in JOB_FILES:
        (job_dir / name).write_bytes(b"x")
    path = job_dir / "result.json"
    path.write_text(json.dumps(data))
    return path


def test_up_to_date_needs_valid_complete_result_of_same_hash(tmp_path):
    job = tmp_path / "job"
    path = _write_result(job, "abc")
    assert is_up_to_date(job, "abc")
    assert not is_up_to_date(job, "other")
    text = path.read_text()
    path.write_text(text[: len(text) // 2])  # truncated
    assert load_result(path) is None and not is_up_to_date(job, "abc")
    path.write_text("[1, 2, 3]")  # valid JSON, not a result
    assert not is_up_to_date(job, "abc")
    path.write_text(json.dumps({"config_hash": "abc", "status": "ok"}))  # keys missing
    assert not is_up_to_date(job, "abc")
    _write_result(job, "abc", status="failed")
    assert not is_up_to_date(job, "abc")  # failed jobs are retried
    _write_result(job, "abc")
    (job / "recording.rrd").unlink()
    assert not is_up_to_date(job, "abc")


def test_clean_stale_temps_removes_only_atomic_leftovers(tmp_path):
    for name in (".result.json.abc123.tmp", ".recording.rrd.x.tmp", "result.json", "keep.tmp"):
        (tmp_path / name).write_text("x")
    (tmp_path / ".hydra").mkdir()
    removed = {p.name for p in clean_stale_temps(tmp_path)}
    assert removed == {".result.json.abc123.tmp", ".recording.rrd.x.tmp"}
    assert sorted(p.name for p in tmp_path.iterdir()) == [".hydra", "keep.tmp", "result.json"]


def test_progress_and_summary_count_only_this_configs_results(tmp_path):
    p = sweep.plan("run", ["-m", "algo=pso,gsa", "name=prog"])
    pso, gsa = p.jobs
    _write_result(pso.job_dir, pso.config_hash)
    _write_result(gsa.job_dir, "stale-hash")
    done, failed = progress.count_done([(j.job_dir, j.config_hash, False) for j in p.jobs], since=0.0)
    assert (done, failed) == (1, 0)
    summary, status = sweep.summarise(p, 1.0)
    assert status == 1 and "1 ok, 0 failed, 1 missing" in summary and "stale result" in summary
    _write_result(gsa.job_dir, gsa.config_hash, status="failed", error="boom")
    summary, status = sweep.summarise(p, 1.0)
    assert status == 1 and "1 failed" in summary and "boom" in summary


#: config_hash of ``algo=pso`` (otherwise the default job): adding algo choices must change no
#: existing hash. 0.2.0's, computed on the code before the baselines (de, cmaes, random) were
#: added, was ff67024d..., 0.3.0's 23a06091...; this is 0.4.0's (the version is part of every hash).
PSO_HASH_BEFORE_BASELINES = "b48949085b2419ee934ed671e880ff05fd15d074b084e0f3061c211a3257c535"


def test_adding_the_baselines_changes_no_existing_hash():
    register_schemas()  # _cfg composes without sweep.plan, which registers them
    assert config_hash(_cfg("algo=pso")) == PSO_HASH_BEFORE_BASELINES
    # the paper's optimisers in experiment=baselines are the jobs of experiment=table2
    table2 = {j.job_dir.name: j.config_hash for j in sweep.plan("run", ["experiment=table2"]).jobs}
    baselines = sweep.plan("run", ["experiment=baselines"])
    assert len(baselines.jobs) == 2 * 6 * 3 * 10 and baselines.root == Path("outputs/baselines")
    paper = {j.job_dir.name: j.config_hash for j in baselines.jobs if j.job_dir.name.split("_")[1].split("-")[0]
             in ("pso", "gsa", "psogsa")}
    shared = set(table2) & set(paper)
    assert len(shared) == len(table2) == 2 * 3 * 3 * 5 and all(table2[k] == paper[k] for k in shared)


def test_baseline_algos_compose_validate_and_hash_apart():
    register_schemas()
    hashes = {algo: config_hash(_cfg(f"algo={algo}", "particles=5")) for algo in ("pso", "de", "cmaes", "random")}
    assert len(set(hashes.values())) == 4
    assert config_hash(_cfg("algo=de", "particles=5", "algo.options.tol=0.01")) != hashes["de"]
    p = sweep.plan("run", ["-m", "algo=de,cmaes,random", "particles=5", "iterations=3", "name=b"])
    assert sorted(j.job_dir.name.split("_")[1] for j in p.jobs) == ["cmaes-paper", "de-paper", "random-paper"]
    with pytest.raises(sweep.PlanError, match=r"particles must be an integer >= 5 for algo de"):
        sweep.plan("run", ["-m", "algo=de,cmaes", "particles=4"])
    with pytest.raises(sweep.PlanError, match=r"algo.options.sigma0 is not a config key.*mutation_min"):
        sweep.plan("run", ["algo=de", "algo.options.sigma0=0.1"])


def test_a_conflict_names_a_left_out_default_by_its_value():
    from pipeline.sweep import config_difference

    default = {"solver": {"rtol": 1e-5}, "seed": 0}  # solver.method left out: expm
    rodas = {"solver": {"rtol": 1e-5, "method": "rodas"}, "seed": 0, "objective": "cvar"}
    assert config_difference(default, rodas) == [
        "objective: 'nominal' (default) there, 'cvar' here",
        "solver.method: 'expm' (default) there, 'rodas' here"]
    assert config_difference({"seed": 0}, {"seed": 1, "extra": 2}) == [
        "extra: (unset) there, 2 here", "seed: 0 there, 1 here"]
    assert config_difference({"duration": 1}, {"duration": 1.0}) == []
