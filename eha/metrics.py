"""Performance measures of a sampled closed-loop run."""

from __future__ import annotations

import numpy as np

from .simulator import Trajectory

METRIC_NAMES = ("sse", "ise", "iae", "itae", "max_abs_error", "chattering", "control_energy",
                "saturated_fraction")


def _trapezoid(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.trapezoid(y, t))


def compute_metrics(traj: Trajectory, u_max: float | None) -> dict[str, float]:
    """All metrics of a trajectory; every value is ``inf`` (``nan`` for ratios) if it diverged.

    Parameters
    ----------
    traj : Trajectory
    u_max : float or None
        Valve limit, V, to tell saturated samples; ``None`` means never saturated.

    Returns
    -------
    dict
        sse : sum of e_k^2 over the samples, cm^2 (eq. 24).
        ise, iae, itae : integrals of e^2 (cm^2 s), |e| (cm s) and t |e| (cm s^2), trapezoidal
            rule on the samples.
        max_abs_error : max |e|, cm.
        chattering : total variation of the applied u per second, sum |u_{k+1} - u_k| / T, V/s.
        control_energy : integral of u^2, V^2 s.
        saturated_fraction : share of samples where the demand exceeds the valve limit.
    """
    if traj.status != "ok":
        return {name: float("inf") for name in METRIC_NAMES[:-1]} | {"saturated_fraction": float("nan")}
    t, e, u = traj.t, traj.e, traj.u
    span = float(t[-1] - t[0]) if t.size > 1 else 1.0
    saturated = (
        np.zeros_like(u, dtype=bool) if u_max is None else np.abs(traj.u_demand) >= u_max
    )
    return {
        "sse": float(np.sum(e * e)),
        "ise": _trapezoid(e * e, t),
        "iae": _trapezoid(np.abs(e), t),
        "itae": _trapezoid(t * np.abs(e), t),
        "max_abs_error": float(np.max(np.abs(e))),
        "chattering": float(np.sum(np.abs(np.diff(u))) / span),
        "control_energy": _trapezoid(u * u, t),
        "saturated_fraction": float(np.mean(saturated)),
    }
