"""What an explicit high-order method would give where a grid spends its time: a measurement
of a candidate for the simulator, not the simulator.

The paper's grid spends most of its simulations near the CSMC's tuned optimum (c1 on its bound,
c2 = 0), where the error rings as an undamped 50 Hz oscillator for the whole run and the loop
is not stiff (S stays outside the boundary layer). There eha's RODAS takes 12,250 steps of
about 0.65 ms (30 a period). This script integrates the same closed loop (eha's own compiled
right-hand side, reference and load) with Dormand and Prince's explicit DOP853 (the tableau of
``scipy.integrate``'s DOP853, its 5(3) error estimate and its 7th-order dense output at the
samples, the step control of scipy's DOP853), on the free branches of the limiters (no switching-point
handling), and compares it with ``eha.sse_batch`` in alternating timings, with the relative SSE
error of both against the converged LSODA reference (rtol 1e-10).

It also runs it at the MSMC's optimum, where S stays inside the boundary layer: there the loop
is stiff (rate Q/phi) and an explicit method exhausts its step budget. A simulator built on it
would switch between the two by a stiffness estimate, carrying over the switching-point
handling, and change the step sequence (a version bump). Run: ``python benchmarks/bench_explicit_candidate.py``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numba
import numpy as np
from scipy.integrate._ivp import dop853_coefficients as dop  # the published tableau, as scipy holds it

import eha
from eha.closed_loop import closed_loop_rhs_at_inputs, inputs_at
from eha.controllers import setting_values
from eha.plant import parameter_values
from eha.simulator import _kernel_args

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "eha"))
from reference_solution import lsoda_sse  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_simulator import TUNED  # noqa: E402

A, C, B, E3, E5, D = (np.ascontiguousarray(x) for x in (dop.A, dop.C, dop.B, dop.E3, dop.E5, dop.D))
STAGES = dop.N_STAGES  # 12; row 12 is f at the step's end, rows 13-15 the dense output's


@numba.njit(error_model="numpy", inline="always")
def _stage(s, t, h, y, k, ys, fw, gains, ctrl, pm, p, ref, base_load, lp, u_max):
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(s):
            acc += A[s, j] * k[j, i]
        ys[i] = y[i] + h * acc
    r, r1, r2, r3, load = inputs_at(t + C[s] * h, ref, base_load, lp)
    closed_loop_rhs_at_inputs(ys, r, r1, r2, r3, load, gains, ctrl, pm, p, u_max, fw)
    for i in range(y.shape[0]):
        k[s, i] = fw[i]


@numba.njit(error_model="numpy")
def dop853_sse(g, ctrl, pm, p, ref, base_load, lp, u_max, duration, sample_time, r_samples, breakpoints,
               rtol, atol, h_max, max_steps):
    """SSE (cm^2) and steps of one run, edge to edge of the reference; inf past the step budget."""
    p, pm, ctrl = parameter_values(p), parameter_values(pm), setting_values(ctrl)
    gains = (g[0], g[1], g[2], g[3])
    n = 4
    k, poly = np.zeros((16, n)), np.zeros((7, n))
    y, ys, y_new, fw = np.zeros(n), np.empty(n), np.empty(n), np.empty(n)
    t, h, steps, segment, rejected = 0.0, 1e-5, 0, 0, False
    n_samples = int(round(duration / sample_time))
    sse, next_sample = (y[0] - r_samples[0]) ** 2, 1
    start_segment = True
    while t < duration and next_sample < n_samples:
        if start_segment:  # f at a segment's start, with the new edge's jerk
            r, r1, r2, r3, load = inputs_at(t, ref, base_load, lp)
            closed_loop_rhs_at_inputs(y, r, r1, r2, r3, load, gains, ctrl, pm, p, u_max, fw)
            for i in range(n):
                k[0, i] = fw[i]
            start_segment = False
        t_stop = min(breakpoints[segment] if segment < breakpoints.shape[0] else duration, duration)
        last = t + h >= t_stop - 1e-12 * max(1.0, t_stop)
        if last:
            h = t_stop - t
        steps += 1
        if steps > max_steps:
            return math.inf, steps
        for s in range(1, STAGES):
            _stage(s, t, h, y, k, ys, fw, gains, ctrl, pm, p, ref, base_load, lp, u_max)
        for i in range(n):
            acc = 0.0
            for j in range(STAGES):
                acc += B[j] * k[j, i]
            y_new[i] = y[i] + h * acc
        r, r1, r2, r3, load = inputs_at(t_stop * (1.0 - 2.2e-16) if last else t + h, ref, base_load, lp)
        closed_loop_rhs_at_inputs(y_new, r, r1, r2, r3, load, gains, ctrl, pm, p, u_max, fw)
        for i in range(n):
            k[STAGES, i] = fw[i]
        err5 = err3 = 0.0
        for i in range(n):
            scale = atol[i] + rtol * max(abs(y[i]), abs(y_new[i]))
            a5 = a3 = 0.0
            for j in range(STAGES + 1):
                a5 += E5[j] * k[j, i]
                a3 += E3[j] * k[j, i]
            err5 += (a5 / scale) ** 2
            err3 += (a3 / scale) ** 2
        norm = 0.0 if err5 == 0.0 and err3 == 0.0 else h * err5 / math.sqrt((err5 + 0.01 * err3) * n)
        if not norm <= 1.0:
            h *= max(0.2, 0.9 * norm ** (-1.0 / 8.0)) if math.isfinite(norm) else 0.1
            rejected = True
            continue
        t_new = t_stop if last else t + h
        if next_sample * sample_time <= t_new + 1e-12 * max(1.0, t_new):
            for s in range(STAGES + 1, 16):
                _stage(s, t, h, y, k, ys, fw, gains, ctrl, pm, p, ref, base_load, lp, u_max)
            for i in range(n):
                dy = y_new[i] - y[i]
                poly[0, i], poly[1, i], poly[2, i] = dy, h * k[0, i] - dy, 2.0 * dy - h * (k[STAGES, i] + k[0, i])
                for q in range(4):
                    acc = 0.0
                    for j in range(16):
                        acc += D[q, j] * k[j, i]
                    poly[3 + q, i] = h * acc
        while next_sample < n_samples:
            ts = next_sample * sample_time
            if ts > t_new + 1e-12 * max(1.0, t_new):
                break
            theta, x1 = min(1.0, (ts - t) / h), 0.0
            for q in range(7):
                x1 = (x1 + poly[6 - q, 0]) * (theta if q % 2 == 0 else 1.0 - theta)
            e = y[0] + x1 - r_samples[next_sample]
            sse += e * e
            next_sample += 1
        fac = 10.0 if norm == 0.0 else min(10.0, 0.9 * norm ** (-1.0 / 8.0))
        h_next = h * (min(1.0, fac) if rejected else fac)
        rejected = False
        for i in range(n):
            y[i], k[0, i] = y_new[i], k[STAGES, i]
        t = t_new
        h = min(h_next, h_max)
        if last:
            segment += 1
            start_segment = True
            h = min(h, 1e-4)
        if abs(y[0]) > 1e3:
            return math.inf, steps
    return sse, steps


def main() -> None:
    scenario = eha.Scenario()
    for name, gains in reversed(TUNED.items()):
        controller = eha.make_controller(name)
        ctrl, pm, plants, loads, ref, lp, u_max, duration, ts, r_samples, bps, _, atol, h_max, _, _ = _kernel_args(
            scenario, controller)
        g = np.array(gains)
        reference = lsoda_sse(scenario, name, g)[0]

        def ours() -> tuple[float, int]:
            b = eha.sse_batch(scenario, controller, g[None, :])
            return float(b.sse[0]), int(b.n_steps[0])

        print(f"{name} optimum {gains}: eha.sse_batch against DOP853 (interleaved, best of 5 each)")
        for rtol in (1e-5, 3e-6, 1e-6, 3e-7, 1e-7):
            def candidate() -> tuple[float, int]:
                return dop853_sse(g, ctrl, pm, plants[0], ref, loads[0], lp, u_max, duration, ts, r_samples, bps,
                                  rtol, atol, h_max, 200_000)

            times = {ours: [], candidate: []}
            for _ in range(5):
                for run in times:
                    t0 = time.perf_counter()
                    run()
                    times[run].append(time.perf_counter() - t0)
            (sse_o, steps_o), (sse_c, steps_c) = ours(), candidate()
            t_o, t_c = 1e3 * min(times[ours]), 1e3 * min(times[candidate])
            err_c = abs(sse_c / reference - 1.0) if math.isfinite(sse_c) else math.inf
            print(f"  DOP853 rtol {rtol:g}: {t_c:7.2f} ms, {steps_c:6d} steps, rel err {err_c:.1e} | ours "
                  f"{t_o:6.2f} ms, {steps_o} steps, rel err {abs(sse_o / reference - 1.0):.1e} | ratio {t_o / t_c:.2f}")


if __name__ == "__main__":
    main()
