"""Rerun recordings: what a job's recording holds and how the viewer opens it (blueprint,
aggregation, gain planes, the job's document and properties), round trips through rerun's own
reader, the thinned trajectory and its error bound, compact chunks, live streaming to a
viewer, rebuilding recordings of the earlier formats, atomicity, non-finite costs, a full disk
and cut-short files."""

from __future__ import annotations

import collections
import errno
import io
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

import pipeline.recording as recording
from pipeline.recording import (APPLICATION_ID, FORMAT2_SERIES, TRAJECTORY_ENTITY, TRAJECTORY_REL_TOL,
                                TRAJECTORY_SERIES, U_LIMITS_ENTITY, JobRecorder, RecordingError, default_blueprint,
                                read_optimiser_record, read_properties, read_recording, rebuild_recording,
                                recorded_trajectory, thin_indices)

GAINS = ["c1", "c2", "Q", "K"]
BOUNDS = np.array([[0.0, 10.0], [0.0, 50.0], [0.0, 1e4], [0.0, 100.0]])
U_MAX = 10.0
JOB = {"name": "msmc_pso-paper_i6_t4_F10500.0_s0", "controller": "msmc", "algo": "pso", "variant": "paper",
       "particles": 6, "iterations": 4, "disturbance": 10500.0, "seed": 0, "version": "0.0.test",
       "config_hash": "abc123", "config": {"particles": 6, "controller": {"name": "msmc", "phi": 1.0}}}


def _trajectory(n: int = 8000) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    r = np.sin(2 * np.pi * 0.25 * t)
    x1 = r + 0.01 * np.sin(2 * np.pi * 3 * t)
    demand = np.sin(5 * t) * 12
    return {"t": t, "r": r, "x1": x1, "e": x1 - r, "x2": np.cos(t), "x3": 50 * np.sin(t),
            "u": np.clip(demand, -U_MAX, U_MAX), "u_demand": demand, "S": np.sin(7 * t), "z": np.cumsum(x1 - r) * 1e-3}


def _optimisation(rng: np.random.Generator, iterations: int = 4, n: int = 6):
    """Synthetic populations with one diverged particle per iteration (1-based, as eha.optim)."""
    best = np.inf
    for it in range(1, iterations + 1):
        pos = rng.uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(n, len(GAINS)))
        costs = rng.uniform(1.0, 100.0, size=n)
        costs[it % n] = np.inf
        best = min(best, costs[np.isfinite(costs)].min())
        yield it, pos, costs, best


def _outcome(steps) -> dict:
    all_pos = np.vstack([s[1] for s in steps])
    all_cost = np.concatenate([s[2] for s in steps])
    best = all_pos[np.argmin(all_cost)]
    return {"best_gains": dict(zip(GAINS, map(float, best))), "best_sse": float(np.min(all_cost)),
            "nominal_sse": float(np.min(all_cost)), "metrics": {"sse": float(np.min(all_cost)), "iae": 0.5},
            "evaluations": len(all_cost), "diverged": int(np.sum(~np.isfinite(all_cost)))}


def _write(path, rng, traj=None, iterations=4):
    steps = list(_optimisation(rng, iterations))
    with JobRecorder(path, recording_name=JOB["name"], gain_names=GAINS, bounds=BOUNDS, job=JOB,
                     u_max=U_MAX) as rec:
        for it, pos, costs, best in steps:
            rec.log_iteration(it, pos, costs, best)
        rec.log_trajectory(traj if traj is not None else _trajectory())
        rec.log_result(**_outcome(steps))
    return steps


def assert_thinned(recorded, t, columns, rel_tol=TRAJECTORY_REL_TOL):
    """``recorded`` (a :func:`recorded_trajectory` frame) is ``columns`` (signal -> samples at
    ``t``) thinned: its times are samples of ``t``, the first and last included; its values
    there are the samples rounded to float32 (as ``trajectory.parquet`` stores them), exactly;
    and each signal's polyline is within ``rel_tol`` of its range of every sample."""
    t = np.asarray(t, dtype=float)
    ts = recorded["t"].to_numpy()
    idx = np.rint((ts - t[0]) / (t[1] - t[0])).astype(int)
    np.testing.assert_allclose(ts, t[idx], rtol=0, atol=1e-12)
    assert idx[0] == 0 and idx[-1] == len(t) - 1 and np.all(np.diff(idx) > 0)
    for key, y in columns.items():
        y = np.asarray(y, dtype=np.float32).astype(float)
        vs = recorded[key].to_numpy()
        np.testing.assert_array_equal(vs, y[idx], err_msg=key)
        tol = rel_tol * np.ptp(y) * (1 + 1e-9) + 1e-15
        assert np.max(np.abs(np.interp(t, ts, vs) - y)) <= tol, key


def assert_same_optimiser(before, after, gain_names, bounds) -> None:
    """Two recordings (paths or :func:`read_recording` frames), of any formats, hold the same
    optimiser progress: the best-so-far SSE exactly, the population's min and median and the
    best-so-far gains to rounding (format 3 stores them as log10 and box fractions), the same
    populations (as box fractions, float32) with the same costs; and ``after``'s populations
    lie on the unit square."""
    bounds = np.asarray(bounds, dtype=float)
    lo, span = bounds[:, 0], bounds[:, 1] - bounds[:, 0]
    a, b = (read_optimiser_record(x, gain_names) for x in (before, after))

    def gains(rec, values):
        return lo + values * span if rec.fractions else values

    def fractions(rec, positions):
        return positions if rec.fractions else (positions - lo) / span

    np.testing.assert_array_equal(a.iterations, b.iterations)
    np.testing.assert_array_equal(a.best_cost, b.best_cost)
    for name in ("cost_min", "cost_median"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(gains(a, a.best_gains), gains(b, b.best_gains), rtol=1e-12,
                               atol=1e-12 * span.max())
    assert sorted(a.population) == sorted(b.population)
    for it, (pos, costs) in a.population.items():
        new_pos, new_costs = b.population[it]
        np.testing.assert_allclose(fractions(b, new_pos), fractions(a, pos), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(new_costs, costs)
        assert b.fractions and np.all((new_pos >= 0) & (new_pos <= 1))


def _signals(traj):
    return {k: v for k, v in traj.items() if k in TRAJECTORY_SERIES}


def _blueprint(path) -> dict[str, dict]:
    """The blueprint store of a recording: entity path -> component -> last value."""
    reader = RrdReader(path)
    [store] = reader.blueprints()
    out: dict[str, dict] = {}
    for chunk in reader.stream(store=store):
        for column, cells in chunk.to_record_batch().to_pydict().items():
            if ":" in column:
                out.setdefault(chunk.entity_path, {})[column] = cells[-1]
    return out


def _static(path, entity) -> dict:
    """The static components logged on ``entity``."""
    out = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == f"/{entity}" and chunk.is_static:
            out |= {k: v[-1] for k, v in chunk.to_record_batch().to_pydict().items() if ":" in k}
    return out


# -- what a job's recording holds, as the viewer opens it ------------------------------------
@pytest.fixture(scope="module")
def job_recording(tmp_path_factory) -> Path:
    """The recording of a real (tiny) tuning job, computed in this process."""
    from hydra.core.global_hydra import GlobalHydra

    from pipeline import sweep
    from pipeline.config import register_schemas
    from pipeline.job import run_job

    root = tmp_path_factory.mktemp("job")
    old = os.getcwd()
    os.chdir(root)
    try:
        register_schemas()
        [job] = sweep.plan("run", ["particles=3", "iterations=2", "duration=1.0", "name=rec"]).jobs
        try:
            cfg = sweep._compose("config", [*job.overrides, "runner.isolate=false"])
        finally:
            GlobalHydra.instance().clear()
        result = run_job(cfg, job.job_dir)
        assert result["status"] == "ok", result.get("error")
        return (root / job.job_dir).resolve()
    finally:
        os.chdir(old)


def test_a_job_recording_opens_readable(job_recording):
    """The issue's checks, on a real job's recording: the blueprint opens on sim_time,
    paused; the trajectory is drawn with min/max aggregation; the population lies on the unit
    square; the job's document holds its best SSE and gains; u_demand and z are logged."""
    import json

    import pandas as pd

    path = job_recording / "recording.rrd"
    result = json.loads((job_recording / "result.json").read_text())
    blueprint = _blueprint(path)
    panel = blueprint["/time_panel"]
    assert panel["TimePanelBlueprint:timeline"] == ["sim_time"]
    assert panel["TimePanelBlueprint:play_state"] == [rrb.components.PlayState.Paused.value]
    tabs = [c for c in blueprint.values() if c.get("ContainerBlueprint:container_kind") == [rrb.components.ContainerKind.Tabs.value]]
    assert len(tabs) == 1 and tabs[0]["ContainerBlueprint:active_tab"][0] == tabs[0]["ContainerBlueprint:contents"][0]
    # no view narrows its range: a time series spans its whole timeline, a plane is latest-at
    assert not any(k.startswith("VisibleTimeRanges") for c in blueprint.values() for k in c)
    names = {c["ViewBlueprint:display_name"][0] for c in blueprint.values() if "ViewBlueprint:display_name" in c}
    assert {"Job", "Integral of the error z [cm s]"} <= names

    style = _static(path, TRAJECTORY_ENTITY)
    assert style["SeriesLines:aggregation_policy"] == [rr.components.AggregationPolicy.MinMax.value]
    assert style["SeriesLines:names"][:2] == ["control demand u_demand [V]", "valve input u [V]"]
    assert _static(path, U_LIMITS_ENTITY)["SeriesLines:visible_series"] == [True, True]

    data = read_recording(path)
    for plane in ("c1_c2", "Q_K"):
        pop = data[f"optimiser/population/{plane}"]
        assert len(pop) == result["iterations"]
        points = np.vstack(pop["Points2D:positions"].to_list())
        assert points.shape == (result["iterations"] * result["particles"], 2)
        assert np.all((points >= 0) & (points <= 1))
        a, b = plane.split("_")
        label = pop["Points2D:labels"].iloc[0][0]
        assert label.startswith(f"{a}=") and f", {b}=" in label and ", SSE=" in label
        assert len(data[f"optimiser/population/{plane}/best"]) == result["iterations"]
        assert f"optimiser/population/{plane}/frame" in data and f"optimiser/population/{plane}/final_best" in data

    doc = data["job"]
    assert doc["TextDocument:media_type"].iloc[-1] == "text/markdown"
    text = doc["TextDocument:text"].iloc[-1]
    assert job_recording.name in text and recording._number(result["best_sse"]) in text
    for gain, value in result["best_gains"].items():
        assert f"{gain} = {recording._number(value)}" in text
    assert result["version"] in text and result["config_hash"] in text

    props = read_properties(path)
    assert props["RecordingInfo"]["name"] == job_recording.name
    assert props["job"]["version"] == result["version"] and props["job"]["config_hash"] == result["config_hash"]
    assert json.loads(props["settings"]["config"]) == result["config"]
    assert props["job"]["controller"] == result["controller"] and "name" not in props["job"]
    assert props["result"]["best_sse"] == result["best_sse"]
    assert {g: props["result"][f"best_gains.{g}"] for g in result["gain_names"]} == result["best_gains"]
    assert {k: props["result"][f"metrics.{k}"] for k in result["metrics"]} == result["metrics"]

    recorded = recorded_trajectory(data)
    traj = pd.read_parquet(job_recording / "trajectory.parquet")
    assert {"u_demand", "z"} <= set(recorded.columns)
    assert_thinned(recorded, traj["t"].to_numpy(), {c: traj[c].to_numpy() for c in TRAJECTORY_SERIES})
    limits = np.vstack(data[U_LIMITS_ENTITY]["Scalars:scalars"].to_list())
    u_max = result["config"]["plant"]["u_max"]
    np.testing.assert_array_equal(limits, [[u_max, -u_max]] * 2)
    assert read_optimiser_record(path, result["gain_names"]).best_cost.tolist() == result["history"]


def test_the_optimiser_tab_opens_on_the_iteration_timeline():
    path = Path(tempfile.mkdtemp()) / "bp.rbl"
    try:
        default_blueprint(GAINS, u_max=U_MAX, active="optimiser").save(APPLICATION_ID, path)
        blueprint = _blueprint(path)
        assert blueprint["/time_panel"]["TimePanelBlueprint:timeline"] == ["iteration"]
        [tabs] = [c for c in blueprint.values()
                  if c.get("ContainerBlueprint:container_kind") == [rrb.components.ContainerKind.Tabs.value]]
        assert tabs["ContainerBlueprint:active_tab"][0] == tabs["ContainerBlueprint:contents"][1]
    finally:
        shutil.rmtree(path.parent)
    with pytest.raises(ValueError, match="active"):
        default_blueprint(GAINS, active="nowhere")


def test_trajectory_round_trip(tmp_path):
    path = tmp_path / "job" / "recording.rrd"
    traj = _trajectory()
    _write(path, np.random.default_rng(0), traj)
    data = read_recording(path)
    assert [e for e in data if e.startswith("trajectory")] == [TRAJECTORY_ENTITY, U_LIMITS_ENTITY]
    batches = data[TRAJECTORY_ENTITY]["Scalars:scalars"]
    assert all(len(b) == len(TRAJECTORY_SERIES) == 9 for b in batches)
    recorded = recorded_trajectory(data)
    assert list(recorded.columns) == ["t", *TRAJECTORY_SERIES]
    assert_thinned(recorded, traj["t"], _signals(traj))
    # (sines of a few Hz need most samples within 1e-5 of their range: about 500 a period)
    assert len(recorded) <= 8000
    # the limit lines span the run
    limits = data[U_LIMITS_ENTITY]
    np.testing.assert_allclose(recording._sim_seconds(limits), [0.0, 7.999], rtol=0, atol=1e-12)


def test_a_settling_run_keeps_few_samples(tmp_path):
    """Step responses that settle, as a tuned controller's: transients keep their samples,
    the settled stretches almost none."""
    t = np.arange(8000) * 1e-3
    phase = t % 2.0
    r = np.where(t % 4.0 < 2.0, 1.0, 0.0)
    x1 = r - np.where(t % 4.0 < 2.0, 1.0, -1.0) * np.exp(-phase / 0.05) * np.cos(40 * phase)
    traj = {"t": t, "r": r, "x1": x1, "e": x1 - r, "x2": np.gradient(x1, t), "x3": 1100 + 50 * x1,
            "u": np.clip(200 * (r - x1), -10, 10), "u_demand": 200 * (r - x1), "S": 30 * (r - x1),
            "z": np.cumsum(x1 - r) * 1e-3}
    path = tmp_path / "recording.rrd"
    with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
        rec.log_trajectory(traj)
    recorded = recorded_trajectory(path)
    assert_thinned(recorded, t, _signals(traj))
    assert len(recorded) < 0.25 * 8000


def test_trajectory_with_zero_tolerance_keeps_every_bend(tmp_path):
    path = tmp_path / "recording.rrd"
    rng = np.random.default_rng(8)
    traj = {"t": np.arange(500) * 1e-3, "u": rng.standard_normal(500)}
    with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
        rec.log_trajectory(traj, rel_tol=0.0)
    recorded = recorded_trajectory(path)
    np.testing.assert_allclose(recorded["t"], traj["t"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(recorded["u"], traj["u"].astype(np.float32))
    assert recorded.drop(columns=["t", "u"]).isna().all().all()  # signals not given: NaN
    assert U_LIMITS_ENTITY not in read_recording(path)  # no u_max, no limit lines


def test_thin_indices_bounds_the_error_everywhere():
    rng = np.random.default_rng(9)
    t = np.arange(4000) * 1e-3
    cases = [np.cumsum(rng.standard_normal(t.size)), np.sign(np.sin(2 * np.pi * t)),
             np.clip(30 * np.sin(5 * t), -10, 10), np.exp(-5 * t) * np.sin(80 * t), np.full(t.size, 3.0)]
    fine = np.linspace(t[0], t[-1], 4 * t.size - 3)  # between samples too: both are polylines
    for y in cases:
        for tol in (0.0, 1e-6, 1e-3, 0.1):
            keep = thin_indices(t, y, tol)
            assert keep[0] == 0 and keep[-1] == t.size - 1 and np.all(np.diff(keep) > 0)
            err = np.abs(np.interp(fine, t[keep], y[keep]) - np.interp(fine, t, y))
            assert err.max() <= tol * (1 + 1e-9) + 1e-12, (tol, err.max())
    # several columns at once, each within its own tolerance, fewer samples than their union
    ys = np.stack(cases[:4], axis=1)
    tols = [1e-3 * np.ptp(y) for y in ys.T]
    keep = thin_indices(t, ys, tols)
    for y, tol in zip(ys.T, tols, strict=True):
        err = np.abs(np.interp(fine, t[keep], y[keep]) - np.interp(fine, t, y))
        assert err.max() <= tol * (1 + 1e-9) + 1e-12
    assert len(keep) <= len(np.unique(np.concatenate([thin_indices(t, y, tol) for y, tol in zip(ys.T, tols)])))
    assert list(thin_indices(t, np.full(t.size, 3.0), 0.0)) == [0, t.size - 1]
    assert list(thin_indices(t[:1], t[:1], 0.1)) == [0]
    with pytest.raises(ValueError, match="strictly increasing"):
        thin_indices(np.zeros(3), np.zeros(3), 0.1)


def test_a_jobs_trajectory_thins_with_the_kernel_compile_thinning_made_ready(tmp_path):
    # a sweep's worker calls compile_thinning before forking each job's child: the child's
    # log_trajectory must find that compiled signature, not load another one from the cache
    code = f"""
import sys
import eha
from pipeline import recording
recording.compile_thinning()
ready = list(recording._thin_run.signatures)
scenario, controller = eha.Scenario(duration=0.5), eha.CSMC()
traj = eha.simulate(scenario, controller, controller.bounds_array().mean(axis=1))
with recording.JobRecorder({str(tmp_path / 'job.rrd')!r}, recording_name='job',
                           gain_names=controller.gain_names, bounds=controller.bounds_array()) as rec:
    rec.log_trajectory({{name: getattr(traj, name) for name in ('t', *recording.TRAJECTORY_SERIES)}})
    rec.close()
added = [s for s in recording._thin_run.signatures if s not in ready]
sys.exit(f'log_trajectory needed another signature: {{added}}' if added else 0)
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_thin_indices_keeps_non_finite_samples_and_gaps():
    t = np.arange(100) * 1e-3
    y = np.linspace(0.0, 1.0, 100)
    y[40:45] = np.nan
    y[99] = np.inf
    keep = thin_indices(t, y, 1e-3)
    assert set(range(40, 45)) | {99} <= set(keep)
    assert {0, 39, 45, 98} <= set(keep)  # each finite stretch keeps its ends
    assert len(keep) == 5 + 1 + 4


def test_a_slow_job_writes_few_chunks(tmp_path):
    """The batcher flushes by size, not every 200 ms: one chunk per entity for a short job
    however slowly it logs (each chunk stores its own schema)."""
    path = tmp_path / "recording.rrd"
    with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
        for it, pos, costs, best in _optimisation(np.random.default_rng(10), iterations=3):
            rec.log_iteration(it, pos, costs, best)
            time.sleep(0.25)
    counts: dict[str, int] = {}
    for chunk in RrdReader(path).stream():
        if not chunk.is_static:
            counts[chunk.entity_path] = counts.get(chunk.entity_path, 0) + 1
    assert counts["/optimiser/best_cost"] == 1 and counts["/optimiser/population/c1_c2"] == 1, counts
    assert set(counts.values()) == {1}, counts


def test_optimiser_round_trip(tmp_path):
    path = tmp_path / "recording.rrd"
    steps = _write(path, np.random.default_rng(1))
    data = read_recording(path)

    best = data["optimiser/best_cost"]
    assert best["iteration"].tolist() == [s[0] for s in steps]
    np.testing.assert_array_equal(best["Scalars:scalars"].to_numpy(), [s[3] for s in steps])
    # what the cost plot draws: log10 of the best so far, the population's min and median
    logs = np.vstack(data["optimiser/log10_cost"]["Scalars:scalars"].to_list())
    finite = [c[np.isfinite(c)] for _, _, c, _ in steps]
    np.testing.assert_allclose(logs, np.log10([[s[3], f.min(), np.median(f)] for s, f in zip(steps, finite)]))

    lo, span = BOUNDS[:, 0], BOUNDS[:, 1] - BOUNDS[:, 0]
    for plane, cols in (("c1_c2", [0, 1]), ("Q_K", [2, 3])):
        pop = data[f"optimiser/population/{plane}"]
        assert pop["iteration"].tolist() == [s[0] for s in steps]
        for (_, pos, _, _), logged in zip(steps, pop["Points2D:positions"], strict=True):
            assert logged.shape == (len(pos), 2)
            # fractions of the box, stored as float32 by rerun
            np.testing.assert_allclose(logged, ((pos - lo) / span)[:, cols], rtol=1e-6, atol=1e-7)
        assert np.all([(p >= 0).all() and (p <= 1).all() for p in pop["Points2D:positions"]])
        frame = data[f"optimiser/population/{plane}/frame"]
        labels = frame["Points2D:labels"].iloc[0].tolist()
        assert f"{GAINS[cols[0]]}={recording._number(BOUNDS[cols[0], 1])}" in labels  # the real values at the ticks

    # Best gains follow the running best particle (never a diverged one), as box fractions.
    fractions = np.vstack(data["optimiser/best_gains_fraction"]["Scalars:scalars"].to_list())
    assert len(fractions) == len(steps)
    all_pos = np.vstack([s[1] for s in steps])
    all_cost = np.concatenate([s[2] for s in steps])
    np.testing.assert_allclose(lo + fractions[-1] * span, all_pos[np.argmin(all_cost)], rtol=1e-12)
    record = read_optimiser_record(path, GAINS)
    assert record.fractions and record.iterations.tolist() == [s[0] for s in steps]
    np.testing.assert_allclose(lo + record.best_gains[-1] * span, all_pos[np.argmin(all_cost)], rtol=1e-12)


def test_gain_colours_and_labels():
    colors = recording.cost_colors(np.array([1.0, 10.0, 100.0, np.inf]))
    assert colors[0].tolist() == list(recording.BLUE) and colors[2].tolist() == list(recording.VERMILLION)
    assert colors[3].tolist() == list(recording.GREY)  # diverged
    assert recording._number(82031.69592) == "82,031.7" and recording._number(0.0) == "0"


def test_each_population_has_a_ramp_of_its_own():
    blue, purple, red, grey = (list(c) for c in (recording.BLUE, recording.PURPLE, recording.VERMILLION,
                                                 recording.GREY))
    populations = [[1.0, 100.0, 10.0], [], [5.0], [np.inf, np.nan], [1e3, np.inf, 1e5, 1e4]]
    colors = recording.cost_colors(np.concatenate(populations), [len(p) for p in populations])
    assert colors.tolist() == [blue, red, purple, blue, grey, grey, blue, grey, red, purple]
    assert colors.tolist() == np.concatenate([recording.cost_colors(np.array(p)) for p in populations]).tolist()


def _contrast(a, b) -> float:
    """WCAG contrast ratio of two sRGB colours."""
    def luminance(c):
        lin = [v / 12.92 if v <= 0.03928 else ((v + 0.055) / 1.055) ** 2.4 for v in np.asarray(c[:3]) / 255]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]
    hi, lo = sorted([luminance(a), luminance(b)], reverse=True)
    return (hi + 0.05) / (lo + 0.05)


def test_colours_read_on_both_themes_and_differ_within_a_plot():
    """Every colour drawn is at least 3:1 against the viewer's dark background and its light one
    (the best-so-far line was black, invisible on the dark theme), and the series a plot shares
    differ (min and median, Q and K were near twins)."""
    dark, light = (13, 13, 13), (248, 248, 248)
    used = {"traj " + k: c for k, (_, c) in TRAJECTORY_SERIES.items()}
    used |= {"cost " + n: c for n, c, _ in recording.LOG_COST_SERIES}
    used |= {f"gain {i}": c for i, c in enumerate(recording._GAIN_COLORS[:4])}
    used |= {"best": recording.BEST_RGB, "grey": recording.GREY, "grid": recording._GRID_RGB}
    used |= {f"ramp {i}": tuple(c) for i, c in enumerate(recording.cost_colors(np.logspace(0, 4, 9)))}
    for name, colour in used.items():
        assert min(_contrast(colour, dark), _contrast(colour, light)) >= 3.0, name
    position = {TRAJECTORY_SERIES[k][1] for k in ("r", "x1")}
    control = {TRAJECTORY_SERIES[k][1] for k in ("u", "u_demand")} | {recording.GREY}  # and the limits
    assert len(position) == 2 and len(control) == 3
    assert len({c for _, c, _ in recording.LOG_COST_SERIES}) == 3 and len(set(recording._GAIN_COLORS[:4])) == 4


def test_job_document(tmp_path):
    path = tmp_path / "recording.rrd"
    steps = _write(path, np.random.default_rng(12))
    outcome = _outcome(steps)
    text = read_recording(path)["job"]["TextDocument:text"].iloc[-1]
    assert text.startswith(f"**{JOB['name']}**") and "MSMC tuned by PSO (paper), 6 particles x 4 iterations" in text
    assert f"| best SSE (the tuning objective) | {recording._number(outcome['best_sse'])} cm^2 |" in text
    assert "| iae | 0.5 |" in text and "config_hash `abc123`" in text and 'controller.phi: 1.0' in text
    doc = recording.job_document(JOB, {"best_gains": {"c1": 10.0, "c2": 25.0, "Q": 0.0, "K": 1.0},
                                       "best_sse": 1.0}, GAINS, BOUNDS)
    assert "| c1 | 10 | [0, 10] | 1.000, on a bound |" in doc and "| c2 | 25 | [0, 50] | 0.500 |" in doc
    assert "| Q | 0 | [0, 10,000] | 0.000, on a bound |" in doc
    running = recording.job_document(JOB, None, GAINS, BOUNDS)
    assert "Running" in running and "best SSE" not in running


def test_properties_keep_their_types_from_job_to_job(tmp_path):
    """Rerun fixes a property field's type the first time a process logs its name: a job
    without a nominal SSE must not make the next job's a string (and so lose it)."""
    for i, nominal in enumerate([None, 2.5]):
        with JobRecorder(tmp_path / f"{i}.rrd", recording_name="x", gain_names=GAINS, bounds=BOUNDS, job=JOB) as rec:
            rec.log_result(best_gains=dict(zip(GAINS, [1, 2, 3, 4])), best_sse=2, nominal_sse=nominal,
                           metrics={"iae": 1, "sse": 2.0}, evaluations=10, diverged=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        first, second = (read_properties(tmp_path / f"{i}.rrd")["result"] for i in range(2))
    assert "nominal_sse" not in first and second["nominal_sse"] == 2.5
    assert second["metrics.iae"] == 1.0 and second["best_gains.c1"] == 1.0 and second["evaluations"] == 10


def test_recording_metadata_and_blueprint(tmp_path):
    path = tmp_path / "recording.rrd"
    _write(path, np.random.default_rng(2), iterations=2)
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == [APPLICATION_ID]
    assert reader.blueprints(), "a default blueprint is embedded"
    assert _blueprint(path)["/time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    # the control plot's range shows the limits: +-1.25 u_max
    axes = [c["ScalarAxis:range"] for c in _blueprint(path).values() if "ScalarAxis:range" in c]
    assert [[-1.25 * U_MAX, 1.25 * U_MAX]] in axes


def _blueprint_content(path) -> collections.Counter:
    """:func:`_blueprint` without the random ids of its views and containers: each entity's
    components, the ids in their paths masked, those that hold ids (a container's contents,
    a tab, the viewport's root) left out."""
    ids = {"ContainerBlueprint:contents", "ContainerBlueprint:active_tab", "ViewportBlueprint:root_container"}
    return collections.Counter((re.sub(r"[0-9a-f]{8}(-[0-9a-f]{4}){3}-[0-9a-f]{12}", "<id>", entity), name, str(value))
                               for entity, components in _blueprint(path).items()
                               for name, value in components.items() if name not in ids)


def test_each_recording_has_the_blueprint_rerun_saves_also_when_it_was_made_for_an_earlier_one(tmp_path):
    # a process makes a blueprint's chunks once (for the first recording of the same gains,
    # bounds and saturation) and sends them again to each later one
    for k, u_max in enumerate([U_MAX, U_MAX, 2 * U_MAX]):
        path = tmp_path / f"{k}.rrd"
        with JobRecorder(path, recording_name=f"job{k}", gain_names=GAINS, bounds=BOUNDS, u_max=u_max) as rec:
            rec.log_trajectory(_trajectory(100))
        saved = tmp_path / f"saved{k}.rrd"
        stream = rr.RecordingStream(APPLICATION_ID)
        stream.save(saved, default_blueprint(GAINS, u_max=u_max))
        stream.disconnect()
        assert _blueprint_content(path) == _blueprint_content(saved)
        assert [[-1.25 * u_max, 1.25 * u_max]] in [c["ScalarAxis:range"] for c in _blueprint(path).values()
                                                   if "ScalarAxis:range" in c]
        assert read_recording(path)[TRAJECTORY_ENTITY].shape[0] > 0
    assert _blueprint(tmp_path / "0.rrd") == _blueprint(tmp_path / "1.rrd")


def test_non_finite_costs_logged_as_nan(tmp_path):
    path = tmp_path / "recording.rrd"
    pos = np.array([[1.0, 2.0, 3.0, 4.0], [np.inf, 1e9, -5.0, 50.0], [np.nan, 1.0, 1.0, 1.0]])
    with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
        rec.log_iteration(1, pos, np.array([np.inf, np.nan, np.inf]), np.inf)
        rec.log_iteration(2, pos, np.array([np.inf, 3.0, np.inf]), 3.0)
    data = read_recording(path)
    best = data["optimiser/best_cost"]["Scalars:scalars"].to_numpy()
    assert np.isnan(best[0]) and best[1] == 3.0
    assert np.isnan(data["optimiser/log10_cost"]["Scalars:scalars"].iloc[0]).all()
    pts = data["optimiser/population/c1_c2"]["Points2D:positions"].iloc[0]
    # Out-of-box and infinite positions are clipped onto the unit square, NaN ones dropped.
    assert pts.shape == (2, 2) and np.all((pts >= 0) & (pts <= 1))
    assert pts[1].tolist() == [1.0, 1.0]
    labels = data["optimiser/population/c1_c2"]["Points2D:labels"].iloc[0].tolist()
    assert labels[0].endswith("SSE=inf") and labels[1].endswith("SSE=nan")
    assert len(data["optimiser/best_gains_fraction"]) == 1  # from the first finite cost on


def test_exception_leaves_no_file(tmp_path):
    path = tmp_path / "job" / "recording.rrd"
    with pytest.raises(RuntimeError, match="boom"):
        with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
            rec.log_iteration(1, np.ones((3, 4)), np.ones(3), 1.0)
            raise RuntimeError("boom")
    assert not path.exists()
    assert list(path.parent.iterdir()) == []


def test_exception_keeps_previous_recording(tmp_path):
    path = tmp_path / "recording.rrd"
    _write(path, np.random.default_rng(3), iterations=2)
    before = path.read_bytes()
    with pytest.raises(ValueError):
        with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
            rec.log_iteration(1, np.ones((3, 2)), np.ones(3), 1.0)  # wrong width
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["recording.rrd"]
    with pytest.raises(ValueError, match="bounds has 2 rows"):
        JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS[:2])
    assert path.read_bytes() == before


def test_no_file_until_close(tmp_path):
    path = tmp_path / "recording.rrd"
    rec = JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS)
    rec.log_trajectory({"t": np.arange(10) * 1e-3, "x1": np.zeros(10)})
    assert not path.exists()
    rec.close()
    rec.close()  # idempotent
    assert path.is_file()
    # a constant series keeps its two ends
    assert recorded_trajectory(path)["x1"].tolist() == [0.0, 0.0]


def test_trajectory_requires_time(tmp_path):
    with JobRecorder(tmp_path / "r.rrd", recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
        with pytest.raises(KeyError):
            rec.log_trajectory({"x1": np.zeros(3)})


# -- live to a viewer ----------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(not os.path.exists(recording.rerun_executable()), reason="no rerun CLI")
def test_a_job_streams_live_to_a_viewer(tmp_path):
    """With ``live``, the same recording (same id) reaches a gRPC server, here one that
    ``rr.serve_grpc`` hosts in this process (as a viewer's would), while the file is written
    as ever; a client that connects later (the rerun CLI, saving what it is sent) gets it all."""
    server = rr.RecordingStream("eha-live-test-server", recording_id="server")
    url = server.serve_grpc(grpc_port=_free_port())
    try:
        path = tmp_path / "recording.rrd"
        steps = list(_optimisation(np.random.default_rng(13), iterations=3))
        with JobRecorder(path, recording_name="live-job", gain_names=GAINS, bounds=BOUNDS, job=JOB,
                         u_max=U_MAX, live=url) as rec:
            assert rec._live is not None
            for it, pos, costs, best in steps:
                rec.log_iteration(it, pos, costs, best)
            rec.log_trajectory(_trajectory(500))
            rec.log_result(**_outcome(steps))
        [store] = RrdReader(path).recordings()
        received = tmp_path / "received.rrd"
        client = subprocess.Popen([recording.rerun_executable(), url, "--save", str(received),
                                   "--port", str(_free_port())],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ, RUST_LOG="error"))
        try:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:  # the client writes as it receives
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # no footer: it is still writing
                        reader = RrdReader(received)
                        ours = [s for s in reader.recordings() if s.application_id == APPLICATION_ID]
                        entities = {c.entity_path for c in reader.stream(store=ours[0])} if ours else set()
                    if {"/trajectory", "/optimiser/population/c1_c2", "/job"} <= entities:
                        break
                except Exception:  # noqa: BLE001 - not written yet
                    pass
                time.sleep(0.2)
            else:
                pytest.fail(f"the live stream did not arrive: {received}")
        finally:
            client.terminate()
            client.wait(10)
        assert [s.recording_id for s in ours] == [store.recording_id]
    finally:
        server.disconnect()
    # the file is complete, as without the live stream
    assert len(read_recording(path)["optimiser/best_cost"]) == 3


def test_no_viewer_listening_costs_a_warning_not_the_job(tmp_path, caplog):
    path = tmp_path / "recording.rrd"
    started = time.monotonic()
    with caplog.at_level("WARNING", logger="pipeline.recording"):
        with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS,
                         live=f"rerun+http://127.0.0.1:{_free_port()}/proxy") as rec:
            assert rec._live is None
            rec.log_trajectory(_trajectory(100))
        with JobRecorder(tmp_path / "other.rrd", recording_name="y", gain_names=GAINS, bounds=BOUNDS,
                         live="http://not-a-rerun-url") as rec:
            assert rec._live is None
    assert time.monotonic() - started < 10
    assert "no live Rerun viewer at rerun+http://127.0.0.1:" in caplog.text and "recorded to its file only" in caplog.text
    assert len(recorded_trajectory(path)) >= 2


def test_live_url_comes_from_the_environment(monkeypatch):
    monkeypatch.delenv(recording.LIVE_ENV, raising=False)
    assert recording.live_url() is None
    monkeypatch.setenv(recording.LIVE_ENV, "rerun+http://127.0.0.1:9876/proxy")
    assert recording.live_url() == "rerun+http://127.0.0.1:9876/proxy"
    assert recording._grpc_address("rerun+http://viewer:9000/proxy") == ("viewer", 9000)
    assert recording._grpc_address("rerun://viewer/proxy") == ("viewer", 9876)


# -- recordings of the earlier formats -----------------------------------------------------
#: The earlier format's trajectory entities: signal -> (entity, legend label, RGB colour).
FORMAT1_ENTITIES = {
    "r": ("trajectory/position/reference", "reference r [cm]", (128, 128, 128)),
    "x1": ("trajectory/position/x1", "position x1 [cm]", (31, 119, 180)),
    "e": ("trajectory/error", "error e = x1 - r [cm]", (214, 39, 40)),
    "x2": ("trajectory/velocity", "velocity x2 [cm/s]", (44, 160, 44)),
    "x3": ("trajectory/pressure", "load pressure x3 [N/cm^2]", (148, 103, 189)),
    "u": ("trajectory/control", "control u [V]", (255, 127, 14)),
    "S": ("trajectory/sliding", "sliding variable S", (23, 190, 207)),
}


def format2_blueprint(gain_names, bounds) -> rrb.Blueprint:
    """The default blueprint formats 1 and 2 wrote (its size is most of a small recording's)."""
    def signals(name, keys, *, legend=False):
        visible = [key in keys for key in FORMAT2_SERIES]
        return rrb.TimeSeriesView(name=name, origin="trajectory", defaults=[rr.SeriesLines(visible_series=visible)],
                                  **({} if legend else {"plot_legend": rrb.PlotLegend(visible=False)}))

    planes = [rrb.Spatial2DView(
        name=f"Population ({gain_names[a]}, {gain_names[b]})", origin=f"optimiser/population/{gain_names[a]}_{gain_names[b]}",
        visual_bounds=rrb.VisualBounds2D(x_range=list(bounds[a]), y_range=list(bounds[b])))
        for a, b in recording._gain_pairs(gain_names)]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(signals("Position vs reference [cm]", ["r", "x1"], legend=True), signals("Tracking error", ["e"]),
                     signals("Control u [V]", ["u"]), signals("Sliding variable S", ["S"]),
                     rrb.Horizontal(signals("Velocity x2", ["x2"]), signals("Load pressure x3", ["x3"])),
                     name="Best run"),
        rrb.Vertical(rrb.TimeSeriesView(name="Best SSE vs iteration [cm^2]",
                                        contents=["optimiser/best_cost", "optimiser/iteration_cost/**"]),
                     rrb.TimeSeriesView(name="Best gains vs iteration", origin="optimiser/best_gains"),
                     rrb.Horizontal(*planes), name="Optimiser"),
        column_shares=[3, 2]), collapse_panels=False)


class Format2Recorder(JobRecorder):
    """:class:`JobRecorder` as format 2 wrote: a blueprint of its own, the optimiser's raw
    series (best-so-far SSE, the population's min and median, the best gains in gain units),
    the populations in gain units labelled ``SSE=<cost>``, the search boxes, and the
    trajectory as one batch of the seven signals of :data:`FORMAT2_SERIES`. It takes (and
    ignores) what today's job passes (``job``, ``u_max``, ``live``, :meth:`log_result`)."""

    def __init__(self, *args, job=None, u_max=None, live=None, **kwargs):
        super().__init__(*args, **kwargs)

    def _blueprint(self):
        return format2_blueprint(self.gain_names, self.bounds)

    def _log_static(self):
        self._rec.log("optimiser/best_cost", rr.SeriesLines(names="best-so-far SSE [cm^2]", colors=[(0, 0, 0)]),
                      static=True)
        for name in self.gain_names:
            self._rec.log(f"optimiser/best_gains/{name}", rr.SeriesLines(names=name), static=True)
        for a, b in self._pairs:
            lo, hi = self.bounds[[a, b], 0], self.bounds[[a, b], 1]
            self._rec.log(f"optimiser/population/{self.gain_names[a]}_{self.gain_names[b]}/bounds",
                          rr.Boxes2D(mins=[lo], sizes=[hi - lo]), static=True)

    def log_iteration(self, iteration, positions, costs, best_cost, *, population=True):
        positions, costs = np.asarray(positions, float), np.asarray(costs, float)
        self._rec.set_time("iteration", sequence=int(iteration))
        self._rec.log("optimiser/best_cost", rr.Scalars(best_cost if np.isfinite(best_cost) else np.nan))
        finite = costs[np.isfinite(costs)]
        if finite.size:
            self._rec.log("optimiser/iteration_cost/min", rr.Scalars(float(finite.min())))
            self._rec.log("optimiser/iteration_cost/median", rr.Scalars(float(np.median(finite))))
        self._update_best(positions, costs)
        if self._best_position is not None:
            for name, value in zip(self.gain_names, self._best_position):
                self._rec.log(f"optimiser/best_gains/{name}", rr.Scalars(float(value)))
        if population:
            pts = np.clip(positions, self.bounds[:, 0], self.bounds[:, 1])
            keep = np.isfinite(pts).all(axis=1)
            for a, b in self._pairs:
                self._rec.log(f"optimiser/population/{self.gain_names[a]}_{self.gain_names[b]}", rr.Points2D(
                    pts[keep][:, [a, b]], colors=recording.cost_colors(costs)[keep],
                    labels=[f"SSE={c:.6g}" for c in costs[keep]], show_labels=False))

    def log_trajectory(self, columns, **_):
        t = np.asarray(columns["t"], dtype=float)
        values = np.column_stack([recording.as_float32(np.asarray(columns[k], float)) for k in FORMAT2_SERIES])
        tols = [TRAJECTORY_REL_TOL * np.ptp(v) for v in values.T]
        keep = thin_indices(t, values, tols)
        self._rec.log("trajectory", rr.SeriesLines(names=list(FORMAT2_SERIES)), static=True)
        self._rec.send_columns("trajectory", indexes=[rr.TimeColumn("sim_time", duration=np.rint(t[keep] * 1e9).astype(
            "timedelta64[ns]"))], columns=rr.Scalars.columns(scalars=values[keep].reshape(-1)).partition(
            np.full(keep.size, len(FORMAT2_SERIES))))

    def log_result(self, **_):
        pass


class Format1Recorder(Format2Recorder):
    """As format 1 wrote: format 2's optimiser, the chunk batcher's 200 ms tick, and every
    trajectory sample, float64, each signal on its own entity."""

    def __init__(self, *args, **kwargs):
        tick, recording._BATCH_FLUSH_TICK = recording._BATCH_FLUSH_TICK, 0.2
        try:
            super().__init__(*args, **kwargs)
        finally:
            recording._BATCH_FLUSH_TICK = tick

    def log_trajectory(self, columns, **_):
        t = np.asarray(columns["t"], dtype=float)
        times = rr.TimeColumn("sim_time", duration=np.rint(t * 1e9).astype("timedelta64[ns]"))
        for key, (entity, label, rgb) in FORMAT1_ENTITIES.items():
            if key in columns:
                self._rec.log(entity, rr.SeriesLines(names=label, colors=[rgb]), static=True)
                self._rec.send_columns(entity, indexes=[times],
                                       columns=rr.Scalars.columns(scalars=np.asarray(columns[key], dtype=float)))


def write_legacy(cls, path, rng, traj, iterations=4):
    """A recording of an earlier format, with ``iterations`` synthetic iterations."""
    steps = list(_optimisation(rng, iterations))
    with cls(path, recording_name="msmc-pso-test", gain_names=GAINS, bounds=BOUNDS) as rec:
        for it, pos, costs, best in steps:
            rec.log_iteration(it, pos, costs, best)
        rec.log_trajectory(traj)
    return steps


def _result(steps) -> dict:
    """What rebuild_recording reads of a job's result.json."""
    outcome = _outcome(steps)
    return {**{k: JOB[k] for k in recording._IDENTITY_KEYS}, "config": {"plant": {"u_max": U_MAX}},
            "best_gains": outcome["best_gains"], "best_sse": outcome["best_sse"], "nominal_sse": outcome["nominal_sse"],
            "metrics": outcome["metrics"], "evaluations": outcome["evaluations"],
            "diverged_evaluations": outcome["diverged"], "bound_limited": []}


@pytest.mark.parametrize("legacy", [Format1Recorder, Format2Recorder], ids=["format1", "format2"])
def test_rebuild_recording_brings_an_earlier_format_up_to_date(tmp_path, legacy):
    old, new = tmp_path / "old.rrd", tmp_path / "new.rrd"
    traj = _trajectory()
    steps = write_legacy(legacy, old, np.random.default_rng(11), traj)
    before = read_recording(old)
    if legacy is Format1Recorder:
        assert len(before["trajectory/error"]) == 8000
    rebuild_recording(old, new, trajectory=traj, gain_names=GAINS, bounds=BOUNDS, recording_name="x",
                      result=_result(steps))
    after = read_recording(new)
    assert_same_optimiser(old, new, GAINS, BOUNDS)
    assert_same_optimiser(before, after, GAINS, BOUNDS)  # from frames too
    assert "optimiser/iteration_cost/min" not in after and "optimiser/log10_cost" in after
    assert [e for e in after if e.startswith("trajectory")] == [TRAJECTORY_ENTITY, U_LIMITS_ENTITY]
    assert_thinned(recorded_trajectory(after), traj["t"], _signals(traj))
    # the earlier formats read back through the same helper (format 1 every sample)
    earlier = recorded_trajectory(before)
    assert earlier["u_demand"].isna().all() and earlier["z"].isna().all()
    if legacy is Format1Recorder:
        np.testing.assert_array_equal(earlier["x1"], traj["x1"])
    else:
        assert_thinned(earlier, traj["t"], {k: traj[k] for k in FORMAT2_SERIES})
    [a], [b] = RrdReader(old).recordings(), RrdReader(new).recordings()
    assert b.recording_id == a.recording_id and b.application_id == APPLICATION_ID
    assert _blueprint(new)["/time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    text = after["job"]["TextDocument:text"].iloc[-1]
    assert recording._number(_result(steps)["best_sse"]) in text
    assert read_properties(new)["result"]["best_sse"] == _result(steps)["best_sse"]
    # in place, as the migration of a job folder does it; and once more from format 3
    rebuild_recording(old, old, trajectory=traj, gain_names=GAINS, bounds=BOUNDS, recording_name="x",
                      result=_result(steps))
    rebuild_recording(old, old, trajectory=traj, gain_names=GAINS, bounds=BOUNDS, recording_name="x",
                      result=_result(steps))
    again = read_recording(old)
    assert set(again) == set(after)
    assert all(len(again[e]) == len(after[e]) for e in after)
    assert_same_optimiser(before, again, GAINS, BOUNDS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.rrd", "old.rrd"]


def test_a_format2_job_folder_is_brought_to_format_3(tmp_path, monkeypatch):
    """The migration path of a job folder: a sweep's plan launches a job of format 2 (it is not
    up to date), the job skips as up to date and rebuilds its recording in today's layout
    (job._reuse -> results.migrate_artefacts -> rebuild_recording); nothing is recomputed."""
    import json

    from hydra.core.global_hydra import GlobalHydra

    import pipeline.job as job_module
    from pipeline import sweep
    from pipeline.config import register_schemas
    from pipeline.results import ARTEFACT_FORMAT, ARTEFACTS, file_record, load_result

    monkeypatch.chdir(tmp_path)
    register_schemas()
    args = ["particles=3", "iterations=2", "duration=1.0", "name=f2"]
    [job] = sweep.plan("run", args).jobs
    try:
        cfg = sweep._compose("config", [*job.overrides, "runner.isolate=false"])
    finally:
        GlobalHydra.instance().clear()
    with monkeypatch.context() as m:
        m.setattr(job_module, "JobRecorder", Format2Recorder)
        first = job_module.run_job(cfg, job.job_dir)
    result = load_result(job.job_dir / "result.json") | {"artefact_format": 2}
    (job.job_dir / "result.json").write_text(json.dumps(result))
    before = read_recording(job.job_dir / "recording.rrd")
    assert "optimiser/iteration_cost/min" in before and "job" not in before
    assert not sweep.plan("run", args).jobs[0].up_to_date  # launched, so that it converts

    again = job_module.run_job(cfg, job.job_dir)
    assert again["skipped"] and again["best_sse"] == first["best_sse"]
    converted = load_result(job.job_dir / "result.json")
    assert converted["artefact_format"] == ARTEFACT_FORMAT == 3
    assert converted["files"] == {name: file_record(job.job_dir / name) for name in ARTEFACTS}
    assert {k for k in converted if converted[k] != result.get(k)} == {"artefact_format", "files"}
    after = read_recording(job.job_dir / "recording.rrd")
    bounds = [converted["bounds"][g] for g in converted["gain_names"]]
    assert_same_optimiser(before, after, converted["gain_names"], bounds)
    assert recording._number(converted["best_sse"]) in after["job"]["TextDocument:text"].iloc[-1]
    assert _blueprint(job.job_dir / "recording.rrd")["/time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    assert sweep.plan("run", args).jobs[0].up_to_date


def test_rebuild_recording_refuses_a_cut_short_source(tmp_path, good_recording):
    source = tmp_path / "old.rrd"
    source.write_bytes(good_recording[: len(good_recording) // 2])
    with pytest.raises(RecordingError, match="is not a complete Rerun recording"):
        rebuild_recording(source, tmp_path / "new.rrd", trajectory=_trajectory(10), gain_names=GAINS,
                          bounds=BOUNDS, recording_name="x")
    assert not (tmp_path / "new.rrd").exists()


# -- a full disk, a stuck stream, cut-short files --------------------------------------------
class _FillingDisk(io.FileIO):
    """A raw file on a disk with ``room`` bytes free: a write past it takes what still fits
    (as the kernel does), the next one fails with ENOSPC."""

    def __init__(self, path, room: int) -> None:
        super().__init__(path, "w")
        self.room = room

    def write(self, b) -> int:
        if self.room <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = super().write(bytes(memoryview(b)[: self.room]))
        self.room -= n
        return n


class _SlowDisk(io.FileIO):
    def write(self, b) -> int:
        time.sleep(0.2)
        return super().write(b)


def _in_thread(fn, timeout: float = 10.0) -> BaseException | None:
    """Run ``fn`` in a thread, fail unless it ends within ``timeout`` s; return its exception."""
    outcome: dict[str, BaseException] = {}

    def run() -> None:
        try:
            fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            outcome["exc"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout)
    assert not thread.is_alive(), f"still running after {timeout} s"
    return outcome.get("exc")


def _sink_folders() -> set[str]:
    return {p.name for p in Path(tempfile.gettempdir()).glob("rerun-sink-*")}


@pytest.mark.parametrize("where", ["header", "data", "footer"])
def test_full_disk_raises_promptly_and_keeps_previous(tmp_path, monkeypatch, where):
    path = tmp_path / "job" / "recording.rrd"
    _write(path, np.random.default_rng(4), iterations=6)
    before = path.read_bytes()
    room = {"header": 0, "data": 5000, "footer": len(before) - 2000}[where]
    sinks = _sink_folders()
    monkeypatch.setattr(recording, "_open_output", lambda p: _FillingDisk(p, room))

    started = time.monotonic()
    exc = _in_thread(lambda: _write(path, np.random.default_rng(4), iterations=6))
    assert time.monotonic() - started < 10
    assert isinstance(exc, OSError) and exc.errno == errno.ENOSPC, repr(exc)
    assert str(path) in str(exc)
    # The old recording is untouched, no temporary file is left, no FIFO folder either.
    assert path.read_bytes() == before
    assert [p.name for p in path.parent.iterdir()] == ["recording.rrd"]
    assert _sink_folders() <= sinks


def test_write_error_surfaces_while_logging(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_open_output", lambda p: _FillingDisk(p, 0))
    path = tmp_path / "recording.rrd"
    rec = JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS)
    pos, costs = np.ones((3, 4)), np.ones(3)
    with pytest.raises(OSError) as info:
        deadline = time.monotonic() + 10
        it = 0
        while time.monotonic() < deadline:  # the copy thread meets the full disk meanwhile
            rec.log_iteration(it, pos, costs, 1.0)
            it += 1
            time.sleep(0.01)
    assert info.value.errno == errno.ENOSPC
    with pytest.raises(OSError):
        rec.close()
    assert list(tmp_path.iterdir()) == []


def test_flush_timeout_is_a_recording_error(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "_open_output", lambda p: _SlowDisk(p, "w"))
    monkeypatch.setattr(recording, "FLUSH_TIMEOUT_S", 0.5)
    path = tmp_path / "recording.rrd"
    steps = list(_optimisation(np.random.default_rng(5), iterations=30, n=40))

    def run() -> None:
        with JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS) as rec:
            for it, pos, costs, best in steps:
                rec.log_iteration(it, pos, costs, best)
            rec.log_trajectory(_trajectory())

    exc = _in_thread(run)
    assert isinstance(exc, RecordingError), repr(exc)
    assert "did not flush" in str(exc) and str(path) in str(exc)
    assert list(tmp_path.iterdir()) == []


def test_bytes_reach_the_file_while_logging(tmp_path):
    """Memory stays bounded: once the batcher holds BATCH_FLUSH_BYTES, the stream is copied
    to the temporary file as it comes, not at close."""
    path = tmp_path / "recording.rrd"
    rec = JobRecorder(path, recording_name="x", gain_names=GAINS, bounds=BOUNDS)
    n = 2000  # particles: about 0.2 MB an iteration (with their labels)
    iterations = 3 * recording.BATCH_FLUSH_BYTES // (n * 100)
    try:
        [tmp] = tmp_path.glob(".recording.rrd.*.tmp")

        def size_beyond(size: int) -> int:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:
                if (now := tmp.stat().st_size) > size:
                    return now
                time.sleep(0.02)
            pytest.fail(f"the temporary file stayed at {tmp.stat().st_size} bytes")

        first = size_beyond(0)  # the stream header and the default blueprint
        for it, pos, costs, best in _optimisation(np.random.default_rng(6), iterations=iterations, n=n):
            rec.log_iteration(it, pos, costs, best)
        second = size_beyond(first + recording.BATCH_FLUSH_BYTES // 2)
        rec.log_trajectory(_trajectory())
        assert not path.exists()
    finally:
        rec.close()
    assert path.stat().st_size > second  # the rest, and the footer, at close
    assert len(read_recording(path)["optimiser/population/c1_c2"]) == iterations
    assert len(recorded_trajectory(path)) > 2


@pytest.fixture(scope="module")
def good_recording(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("good") / "recording.rrd"
    _write(path, np.random.default_rng(7), iterations=3)
    return path.read_bytes()


@pytest.mark.parametrize("cut", ["empty", "header", "first message", "half", "footer", "last byte"])
def test_truncated_recording_is_a_recording_error(tmp_path, good_recording, cut):
    n = {"empty": 0, "header": 12, "first message": 100, "half": len(good_recording) // 2,
         "footer": len(good_recording) - 32, "last byte": len(good_recording) - 1}[cut]
    path = tmp_path / "recording.rrd"
    path.write_bytes(good_recording[:n])
    with pytest.raises(RecordingError) as info:
        read_recording(path)
    assert str(info.value).startswith(f"{path} is not a complete Rerun recording (")


def test_corrupt_recording_is_a_recording_error(tmp_path, good_recording):
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"not a recording at all\n" * 10)
    data = bytearray(good_recording)
    data[5000:5016] = b"\xff" * 16  # inside a compressed chunk
    corrupt = tmp_path / "corrupt.rrd"
    corrupt.write_bytes(bytes(data))
    for path in (garbage, corrupt):
        with pytest.raises(RecordingError, match="is not a complete Rerun recording") as info:
            read_recording(path)
        assert str(path) in str(info.value)
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "missing.rrd")
    with pytest.raises(RecordingError):
        read_properties(garbage)


def test_the_screenshot_script_turns_a_blueprint_to_the_optimiser_tab():
    """(The script itself needs a viewer and a Vulkan driver: run by hand, README.)"""
    from pipeline.screenshot import _optimiser_tab

    blueprint = {"/container/a": {"ContainerBlueprint": {"container_kind": "Tabs", "active_tab": "container/run",
                                                          "contents": ["container/run", "container/opt"]}},
                 "/container/run": {"ContainerBlueprint": {"container_kind": "Grid", "contents": []}},
                 "/time_panel": {"TimePanelBlueprint": {"timeline": "sim_time", "play_state": "Paused"}}}
    turned = _optimiser_tab(blueprint)
    assert turned["/container/a"]["ContainerBlueprint"]["active_tab"] == "container/opt"
    assert turned["/time_panel"]["TimePanelBlueprint"] == {"timeline": "iteration", "play_state": "Paused"}
