"""The lean scipy baseline: the closed loop as a scalar plain-Python right-hand side, LSODA.

What a scipy user would write for the default scenario (Table I plant, 10500 N load, the
shaped square wave of 1 cm and 4 s filtered by 20^3/(s + 20)^3, valve limit 10 V, phi = 1,
8 s sampled every 1 ms): eq. (1)-(3) and the control laws with ``math`` on scalars, no
arrays inside the right-hand side, and ``solve_ivp(method="LSODA", rtol=1e-6)`` from edge to
edge of the square wave (its third derivative jumps there) with ``t_eval`` at the samples.
It shares no code with ``eha``, so it is also an independent check of the SSE.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

# Table I
M, S, F, K_EL, W, PA, CD, KL, KV, KC, RHO = 0.33, 10.0, 27.5, 1000.0, 0.05, 2100.0, 0.63, 2.38e-3, 0.017, 2.5e-4, 8.87e-7
C = CD * W * math.sqrt(2.0 / RHO)
LOAD, U_MAX, PHI, FLOOR = 10500.0, 10.0, 1.0, 1e-6
AMPLITUDE, PERIOD, OMEGA = 1.0, 4.0, 20.0
DURATION, TS = 8.0, 1e-3


def reference(t: float) -> tuple[float, float, float, float]:
    """r, r', r'', r''' of the filtered square wave: the sum of one filtered step per edge."""
    r0 = r1 = r2 = r3 = 0.0
    for j in range(int(t // (PERIOD / 2)) + 1):
        height = AMPLITUDE if j % 2 == 0 else -AMPLITUDE
        z = OMEGA * (t - j * PERIOD / 2)
        decay = math.exp(-z)
        r0 += height * (1.0 - decay * (1.0 + z + 0.5 * z * z))
        r1 += height * OMEGA * decay * 0.5 * z * z
        r2 += height * OMEGA ** 2 * decay * (z - 0.5 * z * z)
        r3 += height * OMEGA ** 3 * decay * (1.0 - 2.0 * z + 0.5 * z * z)
    return r0, r1, r2, r3


def _sat(v: float) -> float:
    return max(-1.0, min(1.0, v))


def msmc_rhs(t: float, y, c1: float, c2: float, q: float, k: float) -> list[float]:
    """The MSMC loop, eq. (6), (11), (13) with the load fed forward, and the plant (1)-(3)."""
    x1, x2, x3, z = y
    r, r1, _, _ = reference(t)
    e1 = x1 - r
    s_var = x2 + x3 + c1 * e1 + c2 * z
    demand = (-q * _sat(s_var / PHI) - k * s_var + (K_EL / M) * x1 + (F / M) * x2 - (S / M) * x3 + LOAD / M
              + (S / KC) * x2 + (KL / KC) * x3 - c1 * x2 + c1 * r1 - c2 * x1 + c2 * r)
    g = (C / KC) * KV * math.sqrt(max(PA - x3, FLOOR) / 2.0)
    return _plant(x1, x2, x3, demand / g, e1)


def csmc_rhs(t: float, y, c1: float, c2: float, q: float, k: float) -> list[float]:
    """The conventional SMC on the model without the load, S = e3 + c2 e2 + c1 e1."""
    x1, x2, x3, z = y
    r, r1, r2, r3 = reference(t)
    a = (-K_EL * x1 - F * x2 + S * x3) / M
    e1, e2, e3 = x1 - r, x2 - r1, a - r2
    s_var = e3 + c2 * e2 + c1 * e1
    demand = (-q * _sat(s_var / PHI) - k * s_var - c2 * e3 - c1 * e2 + r3
              + (K_EL / M) * x2 + (F / M) * a + (S / M) * ((S / KC) * x2 + (KL / KC) * x3))
    g = (C / KC) * KV * math.sqrt(max(PA - x3, FLOOR) / 2.0)
    return _plant(x1, x2, x3, demand / ((S / M) * g), e1)


def _plant(x1: float, x2: float, x3: float, u_demand: float, e1: float) -> list[float]:
    u = max(-U_MAX, min(U_MAX, u_demand))
    dx2 = (-K_EL * x1 - F * x2 + S * x3 - LOAD) / M
    dx3 = -(S / KC) * x2 - (KL / KC) * x3 + (C / KC) * math.sqrt(max(PA - x3, 0.0) / 2.0) * KV * u
    return [x2, dx2, dx3, e1]


def lean_sse(controller: str, gains, rtol: float = 1e-6, atol: float = 1e-9) -> tuple[float, int]:
    """SSE (cm^2) of one gain set (c1, c2, Q, K) and the number of right-hand side calls."""
    rhs = {"msmc": msmc_rhs, "csmc": csmc_rhs}[controller]
    t_samples = np.arange(round(DURATION / TS)) * TS
    x1 = np.empty_like(t_samples)
    edges = np.arange(0.0, DURATION + 1e-9, PERIOD / 2)
    y = [0.0, 0.0, 0.0, 0.0]
    nfev = 0
    args = tuple(float(g) for g in gains)
    for a, b in zip(edges[:-1], edges[1:]):
        inside = (t_samples >= a - 1e-12) & (t_samples < b - 1e-12)
        t_eval = np.append(t_samples[inside], b)  # and the edge, where the next segment starts
        sol = solve_ivp(rhs, (a, b), y, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol, args=args)
        nfev += sol.nfev
        if sol.status != 0 or sol.y.shape[1] != t_eval.size or not np.all(np.isfinite(sol.y)):
            return math.inf, nfev
        x1[inside] = sol.y[0, :-1]
        y = sol.y[:, -1]
    ref = np.array([reference(t)[0] for t in t_samples])
    return float(np.sum((x1 - ref) ** 2)), nfev
