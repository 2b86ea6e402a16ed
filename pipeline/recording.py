"""Rerun recordings of one tuning job: the best closed-loop run, the optimiser's progress and
the job's identity, laid out so that a control engineer reads them at a glance.

A :class:`JobRecorder` streams everything into an ``.rrd`` file as it is logged: each
iteration's population is logged and forgotten, so memory stays bounded by Rerun's chunk
batcher and a pipe buffer, not by the number of iterations or particles.

The recorder writes the file itself. Rerun's file sink writes into a private FIFO (a named
pipe, unlinked as soon as both ends are open) and a thread copies the bytes to a temporary
file beside the target. Rerun's own writer thread therefore never sees a disk error (a full
disk used to leave it dead and the stream's flush hanging, or a cut-short file renamed into
place); a failed write is an ordinary :class:`OSError` raised by the next ``log_*`` call or
by :meth:`JobRecorder.close`, and the pipe keeps being drained so nothing blocks. The file is
renamed onto its target only when the recorder closes cleanly and the stream ended with
Rerun's footer, so a failed job never leaves a half-written ``recording.rrd``. The file is
what ``RecordingStream.save`` writes (one stream, default blueprint, footer), so
``rerun rrd verify`` accepts it. Needs ``os.mkfifo`` and ``select.poll`` (POSIX).

(``RecordingStream.binary_stream()`` is no substitute: each ``read()`` returns a complete
stream with its own header and footer, and a file of several such streams fails
``RrdReader`` with a footer CRC error.)

Optionally (``live``, or the environment variable :data:`LIVE_ENV`) the same data also goes to
a running viewer through a second stream (``RecordingStream.connect_grpc``) with the same
recording id. That stream is best effort: a viewer that is not listening, is slow or goes
away costs a warning, never the job or its file (one stream with two sinks would tie the
file's flush to the viewer: Rerun blocks a tee'd stream while a gRPC sink cannot connect).

What a recording holds (format 3 of :data:`pipeline.results.ARTEFACT_FORMAT`), by entity:

``trajectory``
    The best run on the ``sim_time`` timeline: the nine signals of
    :data:`TRAJECTORY_SERIES` (r, x1, e, x2, x3, u, u_demand, S, z) as one batch of scalars
    per sample, so that a sample's 16-byte row id and 8-byte time are stored once, not once
    per signal (each view of the blueprint shows its signals of the batch,
    ``SeriesLines.visible_series``). Drawn with min/max aggregation, so that a plot of 8 000
    samples on a few hundred pixels keeps its peaks and the saturation at +-u_max (the
    viewer's default averages each pixel's samples). The samples are thinned without visible
    loss: those kept are the ones a straight line between kept samples needs to pass within
    :data:`TRAJECTORY_REL_TOL` (1e-5, the integrator's relative tolerance) of each signal's
    range at every simulated sample (:func:`thin_indices`); their values are the ones
    ``trajectory.parquet`` stores (float32). A settled or saturated stretch costs two
    samples, a transient or a chattering control keeps every millisecond it needs: a default
    (MSMC) job keeps about 1 500 of its 8 000 samples, a CSMC job whose control chatters at
    the sampling rate all of them. Every sample of every signal is in ``trajectory.parquet``.
``trajectory/u_limits``
    +-u_max (V) at the first and last sample, drawn as the limit lines of the control plot.
``job``
    A markdown document: which job this is (folder, controller, optimiser, budget, seed,
    load), its best SSE, best gains (value, search box, fraction of the box, on a bound or
    not), the best run's metrics, the version, config hash and the config. The same keys are
    recording properties (``RecordingStream.send_property``; :func:`read_properties`), shown
    in the viewer's recording panel, and as the columns of its table of a sweep's recordings
    (``python -m pipeline record``): ``job`` (controller, algo, variant, particles,
    iterations, disturbance, seed, version, config_hash), ``result`` (``best_sse``,
    ``nominal_sse``, ``evaluations``, ``diverged_evaluations``, ``bound_limited``,
    ``best_gains.<gain>``, ``metrics.<name>``) and ``settings`` (``config``, as JSON text).
``optimiser/best_cost``
    On the ``iteration`` timeline: the best-so-far SSE (cm^2), as the job's ``history``.
``optimiser/log10_cost``
    log10 of the best-so-far, the population's min and its median finite SSE, one batch per
    iteration: what the cost plot draws (Rerun 0.41 has no logarithmic axis, and a linear
    one squashes the best-so-far under the first iterations' median).
``optimiser/best_gains_fraction``
    The best-so-far gains as fractions of their search box (0 = lower bound, 1 = upper), one
    batch per iteration: four gains of scales 1e3 to 1e5 on one readable axis.
``optimiser/population/<g1>_<g2>``
    (``record_population``) every particle of each iteration in the (g1, g2) plane, as
    fractions of the box on the unit square, coloured by its SSE on a log scale within the
    iteration (:func:`cost_colors`), with its real gains and SSE as the label (hover). The
    entity is flipped (a static ``Transform3D``) so that larger gains are up: Rerun's 2D
    views are y-down. Its children: ``best`` (a square around the best-so-far particle, each
    iteration, labelled with its gains), ``frame`` (the unit square, a light grid, ticks and
    the real gain values at them; static) and ``final_best`` (cross-hairs through the job's
    best gains, static, so that the plane says where the search ended on any timeline).

The optimiser's chunks are few: the recorder buffers up to :data:`ITERATION_BATCH` iterations and
sends each entity's as one chunk (``send_columns``), and the chunk batcher flushes what is logged
by size (:data:`BATCH_FLUSH_BYTES`), not every 200 ms, so each entity is one chunk or a few
instead of one per iteration (a chunk carries its own Arrow schema, about 1 kB, and a slow job
used to store more schemas than data).

The blueprint (:func:`default_blueprint`) opens on the best run: a tab per timeline (Rerun's
views draw only the timeline the time panel shows, rerun-io/rerun#6828), the time panel on
``sim_time`` and paused, every plot over its whole timeline, the job document among them.
Open a result with ``rerun path/to/recording.rrd``. :func:`read_recording` reads one back,
and raises :class:`RecordingError` for a file that is not a complete recording.

:func:`rebuild_recording` writes a recording of this format from one of an earlier format (the
optimiser's series read back and logged again in this layout, population positions
normalised with the job's search box; the trajectory logged again from the job's parquet).

Written against rerun-sdk 0.41 (``rr.Scalars``, ``rr.TimeColumn``, ``rr.SeriesLines`` with
``aggregation_policy``, ``rr.TextDocument``, ``rr.AnyValues``, ``RecordingStream.send_columns``,
``send_property``, ``connect_grpc``, ``rr.ChunkBatcherConfig``, ``rerun.chunk.RrdReader``,
``rrb.Tabs``, ``rrb.Grid``, ``rrb.TimePanel``, ``rrb.VisualBounds2D``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import itertools
import json
import logging
import math
import os
import re
import select
import shutil
import socket
import statistics
import sys
import tempfile
import threading
import types
import urllib.parse
import uuid
import warnings
from collections.abc import Mapping, Sequence
from datetime import timedelta
from pathlib import Path
from typing import Any, BinaryIO

import numba
import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings
from rerun.chunk import Chunk, RrdReader

from pipeline.io import Finisher, atomic_path

__all__ = ["APPLICATION_ID", "LIVE_ENV", "TRAJECTORY_ENTITY", "TRAJECTORY_SERIES", "TRAJECTORY_REL_TOL",
           "JobRecorder", "OptimiserRecord", "RecordingError", "default_blueprint", "job_document",
           "job_from_result", "live_url", "outcome_from_result", "read_optimiser_record", "read_properties",
           "read_recording", "rebuild_recording", "recorded_trajectory", "rerun_executable", "thin_indices"]

log = logging.getLogger(__name__)

APPLICATION_ID = "eha-smc-tuning"

#: Seconds the final flush of the stream, and the copy of its last bytes, may take.
FLUSH_TIMEOUT_S = 60.0

#: The environment variable that streams every job live to a viewer, e.g.
#: ``EHA_RERUN_LIVE=rerun+http://127.0.0.1:9876/proxy`` (a viewer started with ``rerun``, or
#: anything ``rr.serve_grpc`` serves). An environment variable rather than a config key: it
#: says where to look, not what is computed, and reaches every worker and forked job as it is.
LIVE_ENV = "EHA_RERUN_LIVE"
#: Seconds the live stream may take to connect (a probe before Rerun's own 5 s attempt) and to
#: hand over its last data when the job ends.
LIVE_CONNECT_TIMEOUT_S = 1.0
LIVE_FLUSH_TIMEOUT_S = 5.0

#: The chunk batcher hands its rows to the file once this many bytes are pending (and at
#: close): what bounds the recorder's memory. No periodic flush: Rerun's default one (every
#: 200 ms) cuts a slow job's stream into a chunk per entity and iteration, each with its own
#: schema, which took a 50-iteration recording from 0.2 to 0.8 MB.
BATCH_FLUSH_BYTES = 1 << 20
#: Optimiser iterations (and particles in them) a recorder buffers before it sends them, one
#: ``send_columns`` per entity: fifteen ``log`` calls an iteration cost about 2 ms (0.1 s of a
#: default job, 25 ms now). A chunk per entity and batch, as the chunk batcher made of the logs
#: before (each chunk carries its schema); the particle limit bounds the buffer's memory for
#: large swarms. A live viewer gets each iteration as it comes.
ITERATION_BATCH, PARTICLE_BATCH = 50, 1250
_BATCH_FLUSH_TICK = timedelta(days=365)

#: The recorded trajectory passes within this fraction of each signal's range (max - min over
#: the run) of every simulated sample: the order of the integrator's relative tolerance
#: (``solver.rtol``, 1e-5). See :func:`thin_indices`.
TRAJECTORY_REL_TOL = 1e-5

ITERATION_TIMELINE = "iteration"
SIM_TIMELINE = "sim_time"

# Colours that read on the viewer's dark theme and on its light one: Okabe-Ito hues at a
# middle luminance, each at least 3.2:1 against the dark background and against the light
# (the non-text contrast of WCAG 1.4.11; black, white, yellow and sky blue fail one of them).
GREY = (128, 128, 128)
BLUE = (0, 127, 198)
GREEN = (0, 145, 100)
ORANGE = (200, 120, 0)
VERMILLION = (213, 94, 0)
PURPLE = (180, 100, 150)
BEST_RGB = (0, 150, 90)

#: The entity of the best run's trajectory: one batch of scalars per sample, in the order of
#: :data:`TRAJECTORY_SERIES`.
TRAJECTORY_ENTITY = "trajectory"
#: Trajectory column -> (legend label, RGB colour), in the order of the logged batch. Signals
#: that share a plot have distinct colours. u_demand and u come first: the limit lines' two
#: series then share their visibility flags in the control plot, and u is drawn over its demand.
TRAJECTORY_SERIES: dict[str, tuple[str, tuple[int, int, int]]] = {
    "u_demand": ("control demand u_demand [V]", PURPLE),
    "u": ("valve input u [V]", ORANGE),
    "r": ("reference r [cm]", GREY),
    "x1": ("position x1 [cm]", BLUE),
    "e": ("error e = x1 - r [cm]", VERMILLION),
    "x2": ("velocity x2 [cm/s]", GREEN),
    "x3": ("load pressure x3 [N/cm^2]", PURPLE),
    "S": ("sliding variable S", GREEN),
    "z": ("integral of the error z [cm s]", BLUE),
}
#: The batch of the earlier format (2), which had neither u_demand nor z.
FORMAT2_SERIES = ("r", "x1", "e", "x2", "x3", "u", "S")
#: +-u_max, two samples of a batch of two scalars (the control plot's limit lines).
U_LIMITS_ENTITY = f"{TRAJECTORY_ENTITY}/u_limits"
#: The job's markdown document (static).
JOB_ENTITY = "job"

BEST_COST_ENTITY = "optimiser/best_cost"
LOG_COST_ENTITY = "optimiser/log10_cost"
#: Series of :data:`LOG_COST_ENTITY`'s batch: (legend label, colour, line width in points).
LOG_COST_SERIES = (("best so far", BLUE, 3.0), ("population min", GREEN, 1.5),
                   ("population median", ORANGE, 1.5))
GAIN_FRACTION_ENTITY = "optimiser/best_gains_fraction"
#: Entities of the earlier formats (1, 2), read by :func:`read_optimiser_record`: the
#: population's min and median SSE and the best-so-far gains in gain units, one scalar each.
ITERATION_COST_ENTITY = "optimiser/iteration_cost"
BEST_GAINS_ENTITY = "optimiser/best_gains"
POPULATION_ENTITY = "optimiser/population"
_GAIN_COLORS = (BLUE, VERMILLION, GREEN, PURPLE, ORANGE, GREY)

# Population colours, low SSE (good) -> high (bad), cool to warm; a diverged particle
# (non-finite cost) is grey, so it stands out without distorting the ramp.
_RAMP = np.array([BLUE, PURPLE, VERMILLION], float)
_DIVERGED_RGB = np.array(GREY, dtype=np.uint8)
#: Radii in user-interface points (negative, in Rerun's convention): the same size whatever
#: the zoom, so a particle on the box's edge stays visible.
_PARTICLE_RADIUS = -3.5
_LINE_RADIUS = -0.75
_GRID_RADIUS = -0.4
_GRID_RGB = (110, 110, 110)
#: Half the side of the square drawn around the best-so-far particle, in box fractions.
_BEST_HALF_SIZE = 0.035
#: Where the ticks of the gain planes go, in box fractions.
_TICKS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: How far the planes' visible range reaches past the unit square (tick labels, markers on
#: the edge), in box fractions.
_PLANE_MARGIN = (-0.2, 1.08)
#: A gain within this fraction of its box's width from a bound is on it (the rule of
#: ``pipeline.validation.BOUND_MARGIN``, for a recording made without the result's list).
_BOUND_MARGIN = 1e-3
#: Labels of the population carry its cost as ``SSE=<value>`` (parsed by
#: :func:`read_optimiser_record`, also in the earlier format's labels).
_SSE_LABEL = re.compile(r"SSE=([^\s,]+)")


def _gain_pairs(gain_names: Sequence[str]) -> list[tuple[int, int]]:
    """Pair consecutive gains, e.g. (c1, c2) and (Q, K); an odd last gain pairs with the first."""
    d = len(gain_names)
    pairs = [(i, i + 1) for i in range(0, d - 1, 2)]
    if d % 2 == 1 and d > 1:
        pairs.append((d - 1, 0))
    return pairs


def _plane_entity(gain_names: Sequence[str], pair: tuple[int, int]) -> str:
    return f"{POPULATION_ENTITY}/{gain_names[pair[0]]}_{gain_names[pair[1]]}"


def _number(value: float) -> str:
    """A gain or cost for a label: six significant digits, thousands separated (``82,031.7``)."""
    return format(float(value), ",.6g")


def cost_colors(costs: np.ndarray, lengths: Sequence[int] | None = None) -> np.ndarray:
    """Map costs to RGB colours on a log scale.

    Parameters
    ----------
    costs : numpy.ndarray
        Shape ``(n,)`` costs (SSE, cm^2); may contain ``inf``/``nan`` for diverged runs.
    lengths : Sequence[int], optional
        The sizes of consecutive populations in ``costs`` (summing to ``n``), each coloured
        on its own ramp; by default one population.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, 3)`` ``uint8`` colours from blue (the lowest log10 SSE of this
        population) through purple to vermillion (the highest), normalised within the
        population so the ramp always spans the current spread; non-finite costs are grey.
    """
    costs = np.asarray(costs, dtype=float).reshape(-1)
    population = np.repeat(np.arange(len(lengths)), lengths) if lengths is not None else np.zeros(costs.size, int)
    colors = np.tile(_DIVERGED_RGB, (costs.size, 1))
    finite = np.isfinite(costs)
    if not finite.any():
        return colors
    # Log of a non-negative SSE; the floor keeps a zero cost finite.
    logc = np.log10(np.maximum(costs[finite], 1e-300))
    which = population[finite]
    low, high = np.full(population.max(initial=0) + 1, np.inf), np.full(population.max(initial=0) + 1, -np.inf)
    np.minimum.at(low, which, logc)
    np.maximum.at(high, which, logc)
    span = (high - low)[which]
    frac = np.divide(logc - low[which], span, out=np.zeros_like(logc), where=span > 0)
    pos = frac * (len(_RAMP) - 1)
    lo = np.floor(pos).astype(int).clip(0, len(_RAMP) - 2)
    w = (pos - lo)[:, None]
    colors[finite] = np.rint(_RAMP[lo] * (1 - w) + _RAMP[lo + 1] * w).astype(np.uint8)
    return colors


def thin_indices(t: np.ndarray, y: np.ndarray, tol: float | Sequence[float]) -> np.ndarray:
    """The samples of ``y(t)`` a polyline needs to pass within ``tol`` of every sample.

    Greedy, one pass with a shrinking cone of slopes: from the last kept sample, a segment to
    sample ``i`` is valid while its slope lies within ``tol`` (vertically) of every sample in
    between; the farthest valid end is kept and becomes the next start. Kept samples keep
    their exact values, the first and last samples are always kept, and the linear
    interpolation of the kept samples differs from ``y`` by at most ``tol`` at every ``t``
    (so between samples too: both are polylines). ``tol = 0`` drops only collinear samples.
    With several columns, a segment must be valid for each (each with its own ``tol``), so
    the kept samples serve all of them at once.

    Non-finite values (a run that stopped) are kept, each of them; the finite stretches
    between them are thinned on their own, so a gap stays a gap.

    Parameters
    ----------
    t : numpy.ndarray
        Shape ``(n,)`` strictly increasing times.
    y : numpy.ndarray
        Shape ``(n,)`` or ``(n, k)`` values.
    tol : float or sequence of float
        Largest deviation allowed, in the units of ``y`` (>= 0), one per column or one for all.

    Returns
    -------
    numpy.ndarray
        Sorted indices into ``t`` and ``y`` (int64).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    y2 = y.reshape(len(y), -1) if y.ndim == 1 else y
    if t.ndim != 1 or y2.ndim != 2 or len(y2) != len(t):
        raise ValueError(f"t must be (n,) and y (n,) or (n, k), got {t.shape} and {y.shape}")
    tols = np.broadcast_to(np.asarray(tol, dtype=float), (y2.shape[1],))
    if not np.all(tols >= 0):
        raise ValueError(f"tol must be >= 0, got {tol!r}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    finite = np.isfinite(y2).all(axis=1)
    cols = np.ascontiguousarray(y2.T)
    # a writable copy: a read-only view (what broadcast_to gives for one tolerance per column)
    # is another signature to numba, which a job's child would load from the cache again
    tols = np.array(tols, dtype=float)
    if finite.all():
        return _thin_run(t, cols, tols, 0, len(t))
    keep = [np.flatnonzero(~finite)]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], finite.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        keep.append(_thin_run(t, cols, tols, int(start), int(stop)))
    return np.unique(np.concatenate(keep))


@numba.njit(cache=True)
def _thin_run(t: np.ndarray, cols: np.ndarray, tols: np.ndarray, start: int, stop: int) -> np.ndarray:
    """:func:`thin_indices` on the finite samples ``start:stop`` of ``cols`` (k, n), compiled
    (a job's trajectory took 0.2 s as a Python loop, about 5 % of a grid job's time)."""
    k = cols.shape[0]
    keep = np.empty(stop - start, dtype=np.int64)
    keep[0] = start
    n_kept = 1
    lo = np.empty(k)
    hi = np.empty(k)
    a = start
    while a < stop - 1:
        ta = t[a]
        lo[:] = -np.inf
        hi[:] = np.inf
        end = a + 1
        for i in range(a + 1, stop):
            dt = t[i] - ta
            valid = True  # does the segment a -> i pass within tol of every sample between?
            closed = False  # can no segment from a reach past i?
            for j in range(k):
                rise = cols[j, i] - cols[j, a]
                slope = rise / dt
                if not (lo[j] <= slope and slope <= hi[j]):
                    valid = False
                lo[j] = max(lo[j], (rise - tols[j]) / dt)
                hi[j] = min(hi[j], (rise + tols[j]) / dt)
                closed = closed or lo[j] > hi[j]
            if valid:
                end = i
            if closed:
                break
        keep[n_kept] = end
        n_kept += 1
        a = end
    return keep[:n_kept].copy()


def compile_thinning() -> None:
    """Compile (or load from numba's cache) the trajectory thinning, so that a forked job
    child or a sweep's workers find it ready."""
    thin_indices(np.arange(3.0), np.zeros((3, 2)), 0.0)


def as_float32(values: np.ndarray) -> np.ndarray:
    """``values`` rounded to float32 (as ``trajectory.parquet`` stores a signal), as float64;
    unchanged if a finite value does not fit a float32."""
    values = np.asarray(values, dtype=float)
    with np.errstate(over="ignore"):
        narrow = values.astype(np.float32)
    return narrow.astype(float) if np.array_equal(np.isfinite(narrow), np.isfinite(values)) else values


#: The tabs of :func:`default_blueprint`, by the name ``active`` takes.
TABS = {"run": "Best run (timeline sim_time)", "optimiser": "Optimiser (timeline iteration)"}


def default_blueprint(gain_names: Sequence[str], *, u_max: float | None = None,
                      active: str = "run") -> rrb.Blueprint:
    """Default viewer layout: a tab per timeline.

    The "Best run" tab plots the trajectory against ``sim_time`` (position and reference,
    error, control with its demand and the +-u_max lines, sliding variable, velocity,
    pressure, integral state) beside the job's document; the "Optimiser" tab the log10 SSE
    and the best gains (as fractions of their box) against ``iteration``, and each gain
    pair's plane. The time panel starts on the active tab's timeline, paused; the blueprint
    and selection panels start collapsed, to give the plots the room.

    Every plot spans its whole timeline, wherever the time cursor is (a time series view's
    default range); a gain plane shows the population at the cursor (a spatial view's
    default, latest at) over its static frame, ticks and final best, so it is never empty.
    Explicit ``time_ranges`` would say the same at 3 kB a view. The planes are unit squares
    whatever the search box, so one blueprint serves every job of a sweep.

    Parameters
    ----------
    gain_names : Sequence[str]
        Names of the tuned gains, in the column order of the logged positions.
    u_max : float, optional
        Valve saturation (V): the control plot's vertical range is +-1.25 u_max, so that the
        limits and the saturated stretches show (a demand far beyond them runs off the plot;
        zoom out to see it). ``None``: the range follows the data.
    active : {"run", "optimiser"}
        The tab shown first, and the time panel's timeline with it.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    if active not in TABS:
        raise ValueError(f"active must be one of {sorted(TABS)}, got {active!r}")

    def signals(name: str, keys: Sequence[str], *, extra: Sequence[str] = (),
                axis_y: rrb.ScalarAxis | None = None) -> rrb.TimeSeriesView:
        # One view of the trajectory's batch: only its signals drawn, and the axis scaled to
        # them. A view default, not an override: 2 kB of blueprint a view instead of 7 kB;
        # it applies to the limit lines too, whose two series come first in the batch
        # order (u_demand, u). No legend: it would list the batch's hidden series too; the
        # title names the colours.
        visible = [key in keys for key in TRAJECTORY_SERIES]
        return rrb.TimeSeriesView(
            name=name, origin=TRAJECTORY_ENTITY, contents=["$origin", *extra],
            defaults=[rr.SeriesLines.from_fields(visible_series=visible)], axis_y=axis_y,
            plot_legend=rrb.PlotLegend(visible=False),
        )

    control_range = None if u_max is None else rrb.ScalarAxis(range=(-1.25 * u_max, 1.25 * u_max))
    run = rrb.Grid(
        signals("Position x1 (blue) and reference r (grey) [cm]", ["r", "x1"]),
        signals("Tracking error e = x1 - r [cm]", ["e"]),
        signals("Valve input u (orange), demand u_demand (pink), limits +-u_max (grey) [V]",
                ["u", "u_demand"], extra=["$origin/u_limits"], axis_y=control_range),
        signals("Sliding variable S", ["S"]),
        signals("Velocity x2 [cm/s]", ["x2"]),
        signals("Load pressure x3 [N/cm^2]", ["x3"]),
        signals("Integral of the error z [cm s]", ["z"]),
        rrb.TextDocumentView(name="Job", origin=JOB_ENTITY),
        grid_columns=2, name=TABS["run"],
    )
    planes = [
        rrb.Spatial2DView(
            name=f"({gain_names[a]}, {gain_names[b]}) in box fractions; colour: log SSE, blue low, red high; "
                 "square: best so far; lines: final best",
            # The parent as origin: the plane's own transform (the flip) then applies.
            origin=POPULATION_ENTITY, contents=[f"{_plane_entity(gain_names, (a, b))}/**"],
            visual_bounds=rrb.VisualBounds2D(x_range=_PLANE_MARGIN, y_range=_PLANE_MARGIN),
        )
        for a, b in _gain_pairs(gain_names)
    ]
    plots = [
        rrb.TimeSeriesView(name="log10 SSE [cm^2] vs iteration: best so far, population min and median",
                           origin=LOG_COST_ENTITY, contents="$origin"),
        rrb.TimeSeriesView(name="Best gains vs iteration, in fractions of the box (0: lower bound, 1: upper)",
                           origin=GAIN_FRACTION_ENTITY, contents="$origin",
                           axis_y=rrb.ScalarAxis(range=(-0.05, 1.05))),
    ]
    # Row by row: a plot beside a plane (or the document, without planes).
    cells = [plots[0], planes[0] if planes else rrb.TextDocumentView(name="Job", origin=JOB_ENTITY),
             plots[1], *planes[1:]]
    optimiser = rrb.Grid(*cells, grid_columns=2, name=TABS["optimiser"])
    return rrb.Blueprint(
        rrb.Tabs(run, optimiser, active_tab=list(TABS).index(active)),
        rrb.TimePanel(timeline=SIM_TIMELINE if active == "run" else ITERATION_TIMELINE,
                      play_state="paused", state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


class RecordingError(RuntimeError):
    """A recording could not be finished, or a file is not a complete Rerun recording."""


def _open_output(path: Path) -> BinaryIO:
    """Open the temporary recording file for writing (tests replace it to fill the disk).

    Unbuffered: what was drained from the pipe is in the operating system's hands, and a
    write error surfaces at the write that hit it.
    """
    return open(path, "wb", buffering=0)  # noqa: SIM115 - closed by the recorder


def _write_all(out: BinaryIO, data: bytes) -> None:
    """Write all of ``data``: a raw file may take only part of it (e.g. just before ENOSPC)."""
    view = memoryview(data)
    while view:
        n = out.write(view)
        if n is None:  # a non-blocking file that could take nothing: not ours, but do not spin
            raise BlockingIOError(errno.EAGAIN, "the recording file took no bytes")
        view = view[n:]


class _PipeDrain:
    """Copy what Rerun's file sink writes into a pipe onto ``out``, in a daemon thread.

    The first write error is kept for the recorder to raise; from then on (or after
    :meth:`discard`) the bytes are read and dropped, so the Rerun writer never blocks on a
    full pipe. The thread ends at end of file (the sink closed the pipe), or once the recorder
    says the sink is gone (:meth:`finish`) and the pipe is empty; either way it closes the
    reading end, so a writer still holding the pipe gets ``EPIPE`` instead of blocking.
    """

    _READ_SIZE = 1 << 16
    _POLL_MS = 50

    def __init__(self, read_fd: int, out: BinaryIO) -> None:
        self._fd = read_fd
        self._out = out
        self.error: BaseException | None = None
        self._discard = threading.Event()
        self._writer_gone = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rrd-drain", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            poller = select.poll()  # not select.select: no limit on the descriptor's number
            poller.register(self._fd, select.POLLIN)
            while True:
                if not poller.poll(self._POLL_MS):
                    if self._writer_gone.is_set():
                        return
                    continue
                try:
                    data = os.read(self._fd, self._READ_SIZE)
                except BlockingIOError:  # the descriptor is non-blocking; nothing after all
                    continue
                if not data:
                    return
                if self.error is None and not self._discard.is_set():
                    try:
                        _write_all(self._out, data)
                    except BaseException as exc:  # noqa: BLE001 - raised by the recorder
                        self.error = exc
        except BaseException as exc:  # noqa: BLE001 - raised by the recorder
            if self.error is None:
                self.error = exc
        finally:
            os.close(self._fd)

    def discard(self) -> None:
        """Drop the rest of the stream instead of writing it."""
        self._discard.set()

    def finish(self, timeout: float) -> bool:
        """Wait for the last bytes once the sink has been shut down; False if they never came."""
        self._writer_gone.set()
        self._thread.join(timeout)
        return not self._thread.is_alive()


def _blueprint_chunks(blueprint: rrb.Blueprint) -> tuple[Chunk, ...]:
    """The chunks Rerun's blueprint stream holds once ``blueprint`` is logged to it (its
    views, containers and panels), read back from a temporary file."""
    memory = rrb.api.create_in_memory_blueprint(application_id=APPLICATION_ID, blueprint=blueprint)
    with tempfile.TemporaryDirectory(prefix="rerun-blueprint-") as folder:
        path = os.path.join(folder, "blueprint.rrd")
        with open(path, "wb") as out:
            out.write(memory.storage.drain_as_bytes())
        reader = RrdReader(path)
        (store,) = reader.blueprints()
        return tuple(reader.stream(store=store).collect().stream())


def _blueprint_storage(chunks: Sequence[Chunk]) -> rerun_bindings.PyMemorySinkStorage:
    """A new blueprint stream holding ``chunks``, as ``save`` takes a default blueprint.

    What ``rr.save`` does with a blueprint object, less its logging: a sink drains its
    blueprint stream, so each recording needs a stream of its own, but the chunks can be the
    same. Building and logging the blueprint takes 7 ms, sending its chunks 1 ms.
    """
    stream = rr.RecordingStream._from_native(rerun_bindings.new_blueprint(
        application_id=APPLICATION_ID, make_default=False, make_thread_default=False, default_enabled=True))
    rr.send_chunks(chunks, recording=stream)
    return stream.memory_recording().storage


def _open_sink(rec: rr.RecordingStream, blueprint: Sequence[Chunk], out: BinaryIO) -> _PipeDrain:
    """Point ``rec``'s file sink, with the default blueprint made of ``blueprint``'s chunks, at
    a fresh FIFO, copied onto ``out`` by a :class:`_PipeDrain`.

    The drain runs before the sink opens the FIFO: ``save`` writes the blueprint before it
    returns, and a blueprint larger than the pipe's buffer (64 KiB) would block it otherwise.
    The FIFO lives in a private temporary folder that is removed before this returns: the
    sink opens its end synchronously in ``save``, after which the pipe needs no name.
    """
    storage = _blueprint_storage(blueprint)
    folder = tempfile.mkdtemp(prefix="rerun-sink-")
    try:
        fifo = os.path.join(folder, "sink.rrd")
        os.mkfifo(fifo, 0o600)
        # Non-blocking, so the open does not wait for a writer; the drain polls before reading.
        drain = _PipeDrain(os.open(fifo, os.O_RDONLY | os.O_NONBLOCK), out)
        try:
            # rr.save(fifo, blueprint), with the blueprint's stream made above
            rerun_bindings.save(path=fifo, default_blueprint=storage, recording=rec.to_native(), write_footer=True)
        except BaseException:
            drain.discard()
            drain.finish(FLUSH_TIMEOUT_S)
            raise
        return drain
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def rerun_executable() -> str:
    """The ``rerun`` command-line program that rerun-sdk installs (``$RERUN_CLI_PATH`` if
    set): the binary itself, not the ``rerun`` Python wrapper, which runs it as a child that
    outlives a terminated wrapper."""
    import rerun_cli

    path = os.environ.get("RERUN_CLI_PATH") or os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
    if sys.platform.startswith("win") and not path.endswith(".exe"):
        path += ".exe"
    return path


def live_url() -> str | None:
    """The viewer every job streams to live (:data:`LIVE_ENV`), or None."""
    return os.environ.get(LIVE_ENV) or None


def _grpc_address(url: str) -> tuple[str, int]:
    """Host and port of a ``rerun+http://host:port/proxy`` URL (ValueError if it is none)."""
    parsed = urllib.parse.urlsplit(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise ValueError(f"not a Rerun gRPC URL (rerun+http://host:port/proxy): {url!r}")
    default = 443 if parsed.scheme == "rerun+https" else 9876
    return parsed.hostname, parsed.port or default


def _open_live(url: str, blueprint: rrb.Blueprint, recording_id: str,
               recording_name: str) -> rr.RecordingStream | None:
    """A second stream of the recording (same id) connected to the viewer at ``url``, or None
    (with a warning) when none listens there: Rerun's own connect waits 5 s and then keeps
    retrying in the background, which a sweep of many jobs should not pay each time."""
    try:
        socket.create_connection(_grpc_address(url), timeout=LIVE_CONNECT_TIMEOUT_S).close()
        live = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        live.set_log_time_enabled(False)
        live.set_log_tick_enabled(False)
        live.connect_grpc(url, default_blueprint=blueprint)
        live.send_recording_name(recording_name)
    except (OSError, ValueError, RuntimeError) as exc:
        log.warning("no live Rerun viewer at %s (%s): %s is recorded to its file only", url,
                    getattr(exc, "strerror", None) or exc, recording_name)
        return None
    return live


def _flat(mapping: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out |= _flat(value, f"{name}.")
        else:
            out[name] = value
    return out


def _property(values: Mapping[str, Any]) -> rr.AnyValues | None:
    """A recording property of plain values: numbers, strings, booleans and lists of numbers
    as they are, anything else as JSON text; a ``None`` is left out (Rerun fixes a field's
    type the first time a process logs its name, so a field must not be text for one job and
    a number for the next); None if nothing is left."""
    fields: dict[str, Any] = {}
    for key, value in values.items():
        if value is None:
            continue
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, (list, tuple)) and value and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            value = [float(v) for v in value]
        elif not isinstance(value, (bool, int, float, str)):
            value = json.dumps(value)
        fields[str(key)] = value
    return rr.AnyValues(**fields) if fields else None


#: Keys of a job's identity (``JobRecorder(job=...)``) shown in its document's heading line.
_IDENTITY_KEYS = ("controller", "algo", "variant", "particles", "iterations", "disturbance", "seed",
                  "version", "config_hash")


def job_document(job: Mapping[str, Any], outcome: Mapping[str, Any] | None, gain_names: Sequence[str],
                 bounds: np.ndarray | None = None) -> str:
    """The markdown document of a job (the recording's ``job`` entity).

    Parameters
    ----------
    job : Mapping
        The job's identity: any of ``name`` (its folder), ``controller``, ``algo``, ``variant``,
        ``particles``, ``iterations``, ``disturbance`` (N), ``seed``, ``version``,
        ``config_hash`` and ``config`` (the resolved config, nested).
    outcome : Mapping, optional
        What :meth:`JobRecorder.log_result` takes (``best_gains``, ``best_sse`` in cm^2, ...);
        None while the job runs.
    gain_names : Sequence[str]
        The gains, in order.
    bounds : numpy.ndarray, optional
        Shape ``(d, 2)`` search box (gain units).

    Returns
    -------
    str
    """
    from pipeline.results import ARTEFACT_FORMAT

    lines = [f"**{job.get('name', 'job')}**", ""]
    if {"controller", "algo"} <= set(job):
        budget = (f", {job['particles']} particles x {job['iterations']} iterations"
                  if {"particles", "iterations"} <= set(job) else "")
        seed = f", seed {job['seed']}" if "seed" in job else ""
        load = f", load {float(job['disturbance']):g} N" if "disturbance" in job else ""
        lines += [f"{str(job['controller']).upper()} tuned by {str(job['algo']).upper()} "
                  f"({job.get('variant', '?')}){budget}{seed}{load}.", ""]
    if outcome is None:
        lines += ["*Running: the best gains and SSE follow when the job ends.*", ""]
    else:
        best_sse, nominal = outcome.get("best_sse"), outcome.get("nominal_sse")
        gains = outcome.get("best_gains") or {}
        # The first row is the table's header: the best SSE and gains on top, in bold.
        sse = f"{_number(best_sse)} cm^2" if best_sse is not None else "none"
        lines += [f"| best SSE (the tuning objective) | {sse} |", "|---|---|",
                  "| best gains | " + ", ".join(f"{g} = {_number(gains[g])}" for g in gain_names if g in gains) + " |"]
        if nominal is not None:
            lines.append(f"| SSE of the best gains, nominal plant | {_number(nominal)} cm^2 |")
        if outcome.get("evaluations") is not None:
            diverged = outcome.get("diverged")
            lines.append(f"| evaluations | {outcome['evaluations']}"
                         + (f" ({diverged} diverged)" if diverged is not None else "") + " |")
        on_bound = set(outcome.get("bound_limited") or ())
        lines += ["", "| best gain | value | search box | fraction of the box |", "|---|---:|---|---:|"]
        for i, name in enumerate(gain_names):
            if name not in gains:
                continue
            value = float(gains[name])
            box, frac = "", ""
            if bounds is not None:
                lo, hi = (float(b) for b in bounds[i])
                box = f"[{_number(lo)}, {_number(hi)}]"
                f = (value - lo) / (hi - lo) if hi > lo else 0.0
                frac = f"{f:.3f}"
                if outcome.get("bound_limited") is None and min(f, 1 - f) <= _BOUND_MARGIN:
                    on_bound.add(name)
            lines.append(f"| {name} | {_number(value)} | {box} | {frac}"
                         + (", on a bound" if name in on_bound else "") + " |")
        metrics = outcome.get("metrics") or {}
        if metrics:
            lines += ["", "| metric of the best run | value |", "|---|---:|"]
            lines += [f"| {key} | {_number(value) if isinstance(value, (int, float)) else value} |"
                      for key, value in metrics.items()]
        lines.append("")
    ident = ", ".join(f"{key} `{job[key]}`" for key in ("version", "config_hash") if key in job)
    lines += ["**Config**", "", f"{ident}{', ' if ident else ''}artefact format {ARTEFACT_FORMAT}.", ""]
    config = job.get("config")
    if isinstance(config, Mapping):
        lines += ["```text", *(f"{key}: {json.dumps(value)}" for key, value in _flat(config).items()), "```"]
    return "\n".join(lines) + "\n"


@dataclasses.dataclass
class _Step:
    """One optimiser iteration, as :meth:`JobRecorder._flush_steps` sends it."""

    iteration: int
    best_cost: float  # cm^2, NaN where not finite
    logs: np.ndarray  # log10 of the best, min and median cost
    best: np.ndarray | None  # best-so-far gains, gain units
    label_cost: float  # the best-so-far cost as its label shows it
    particles: tuple[np.ndarray, np.ndarray] | None  # the population in the box and its costs


#: The default blueprints' chunks made in this process, by their recorder's class (its
#: ``_blueprint``), gains, bounds and saturation.
_BLUEPRINTS: dict[tuple[Any, ...], tuple[Chunk, ...]] = {}
#: The static entities of :meth:`JobRecorder._styling_and_frames` made in this process, by
#: their gains, bounds and saturation (building their archetypes is most of logging them).
_STATIC: dict[tuple[Any, ...], list[tuple[str, tuple[Any, ...]]]] = {}


class JobRecorder:
    """Stream one tuning job into a Rerun ``.rrd`` file, written atomically (and, optionally,
    live to a viewer).

    Use as a context manager. Nothing is accumulated in Python: every ``log_*`` call hands
    its data to Rerun, whose bytes are copied to a temporary file as they come, so memory does
    not grow with the number of iterations.

    A failed write (``ENOSPC``, ...) is raised as :class:`OSError` (naming ``path``) by the
    next ``log_*`` call or by :meth:`close`; a stream that does not flush within
    :data:`FLUSH_TIMEOUT_S` seconds, or that ends without Rerun's footer, raises
    :class:`RecordingError`. Either way the temporary file is removed and ``path`` is left as
    it was. The live stream never raises: its problems are warnings.

    Parameters
    ----------
    path : str or os.PathLike
        Final location of the recording (``recording.rrd``). It is only created (or replaced)
        by a successful :meth:`close`.
    recording_name : str
        Human-readable recording name shown in the viewer (the job's folder name).
    gain_names : Sequence[str]
        Names of the tuned gains, matching the columns of the logged positions.
    bounds : numpy.ndarray
        Shape ``(d, 2)`` search bounds ``[lo, hi]`` per gain, in gain units. Population points
        are clipped into them and drawn as fractions of them on the unit square; the best
        gains are logged as such fractions.
    recording_id : str or uuid.UUID, optional
        The recording's id (default: a new one).
    job : Mapping, optional
        The job's identity (see :func:`job_document`): sent as the ``job`` and ``settings``
        recording properties at once, and written into the ``job`` document by
        :meth:`log_result`.
    u_max : float, optional
        The valve's saturation (V): the limit lines of the control plot. None: no limits.
    live : str, optional
        A viewer's gRPC URL (``rerun+http://127.0.0.1:9876/proxy``) to stream to as well;
        see :func:`live_url`.
    finish : pipeline.io.Finisher, optional
        Where the file's last steps (its ``fsync`` and rename onto ``path``) run once the
        recorder closes: the file is in place when ``finish.wait()`` returns. By default
        :meth:`close` does them.

    Examples
    --------
    >>> with JobRecorder("job/recording.rrd", recording_name="msmc-pso", gain_names=names,
    ...                  bounds=bounds, u_max=10.0) as rec:
    ...     rec.log_iteration(1, positions, costs, best_cost=costs.min())
    ...     rec.log_trajectory({"t": t, "r": r, "x1": x1})
    ...     rec.log_result(best_gains={"c1": 1.0, ...}, best_sse=44.1)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        recording_name: str,
        gain_names: Sequence[str],
        bounds: np.ndarray,
        recording_id: str | uuid.UUID | None = None,
        job: Mapping[str, Any] | None = None,
        u_max: float | None = None,
        live: str | None = None,
        finish: Finisher | None = None,
    ) -> None:
        self.path = Path(path)
        self.recording_name = recording_name
        self.gain_names = list(gain_names)
        self.bounds = np.asarray(bounds, dtype=float).reshape(-1, 2)
        if len(self.bounds) != len(self.gain_names):
            raise ValueError(
                f"bounds has {len(self.bounds)} rows but there are {len(self.gain_names)} gains"
            )
        self.job = dict(job or {})
        self.job.setdefault("name", recording_name)
        self.u_max = None if u_max is None else float(u_max)
        self._pairs = _gain_pairs(self.gain_names)
        # Running best particle: O(d) state, so best gains can be plotted without keeping
        # the history of populations.
        self._best_cost = np.inf
        self._best_position: np.ndarray | None = None
        self._steps: list[_Step] = []  # iterations not sent yet (see ITERATION_BATCH)
        self._buffered_particles = 0
        self._closed = False

        self._stack = contextlib.ExitStack()
        self._durable_here = finish is None
        self._tmp = self._stack.enter_context(atomic_path(self.path, finish=finish))
        self._out: BinaryIO | None = None
        self._drain: _PipeDrain | None = None
        self._rec: rr.RecordingStream | None = None
        self._live: rr.RecordingStream | None = None
        try:
            self._out = _open_output(self._tmp)
            rid = str(recording_id or uuid.uuid4())
            self._rec = rr.RecordingStream(
                APPLICATION_ID, recording_id=rid,
                batcher_config=rr.ChunkBatcherConfig(flush_tick=_BATCH_FLUSH_TICK,
                                                     flush_num_bytes=BATCH_FLUSH_BYTES))
            # Wall-clock timelines make files differ between identical runs and add nothing
            # to an offline analysis; the meaningful timelines are iteration and sim_time.
            self._rec.set_log_time_enabled(False)
            self._rec.set_log_tick_enabled(False)
            key = (type(self)._blueprint, tuple(self.gain_names), self.bounds.tobytes(), self.u_max)
            if key not in _BLUEPRINTS:
                _BLUEPRINTS[key] = _blueprint_chunks(self._blueprint())
            self._drain = _open_sink(self._rec, _BLUEPRINTS[key], self._out)
            if live:
                self._live = _open_live(live, self._blueprint(), rid, recording_name)
            self._rec.send_recording_name(recording_name)
            self._log_static()
        except BaseException as exc:
            self._closed = True
            self._shutdown_quietly()
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise

    def _blueprint(self) -> rrb.Blueprint:
        """The recording's default blueprint, made of the recorder's class, gains, bounds and
        saturation only: its chunks are kept for the next recorder of the same."""
        return default_blueprint(self.gain_names, u_max=self.u_max)

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> JobRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: types.TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort(exc_type, exc, tb)

    # -- the streams -------------------------------------------------------------------------
    def _to_live(self, call) -> None:
        """``call(stream)`` on the live stream, if there is one; a failure drops it."""
        if self._live is None:
            return
        try:
            call(self._live)
        except Exception as exc:  # noqa: BLE001 - the live view is best effort
            log.warning("the live Rerun stream of %s failed (%s); the file goes on", self.recording_name, exc)
            live, self._live = self._live, None
            with contextlib.suppress(Exception):
                live.disconnect()

    def _log(self, entity: str, *data: Any, static: bool = False, file: bool = True) -> None:
        """``RecordingStream.log`` of ``data`` (archetypes) on the file's stream (unless not
        ``file``) and the live one."""
        if file:
            self._rec.log(entity, *data, static=static)
        self._to_live(lambda s: s.log(entity, *data, static=static))

    def _send_columns(self, entity: str, indexes: list, columns: Any) -> None:
        self._rec.send_columns(entity, indexes=indexes, columns=columns)
        self._to_live(lambda s: s.send_columns(entity, indexes=indexes, columns=columns))

    def _send_property(self, name: str, values: Mapping[str, Any]) -> None:
        if (prop := _property(values)) is None:
            return
        self._rec.send_property(name, prop)
        self._to_live(lambda s: s.send_property(name, prop))

    def _fractions(self, values: np.ndarray) -> np.ndarray:
        """Gain values ``(..., d)`` as fractions of their box (0 at the lower bound, 1 at the
        upper; a box of zero width maps to 0)."""
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        return (values - lo) / np.where(hi > lo, hi - lo, 1.0)

    def _gains(self, fractions: np.ndarray) -> np.ndarray:
        """Box fractions ``(..., d)`` as gain values (gain units)."""
        lo, hi = self.bounds[:, 0], self.bounds[:, 1]
        return lo + fractions * (hi - lo)

    # -- logging ---------------------------------------------------------------------------
    def _log_static(self) -> None:
        """Series styling, the gain planes' frames and the job's identity: static, so they
        apply on every timeline."""
        key = (tuple(self.gain_names), self.bounds.tobytes(), self.u_max)
        if key not in _STATIC:
            _STATIC[key] = self._styling_and_frames()
        for entity, archetypes in _STATIC[key]:
            self._log(entity, *archetypes, static=True)
        # The name is the recording's own. The config as one JSON field (a field costs about
        # 0.5 kB of schema, and the config has 40-odd leaves; the document has it a line a
        # key), in a property of its own named to sort after job and result: the viewer's
        # table of a sweep's recordings has a column per field, by property name, and this
        # one is wide.
        self._send_property("job", {k: v for k, v in self.job.items() if k not in ("name", "config")})
        if isinstance(self.job.get("config"), Mapping):
            self._send_property("settings", {"config": json.dumps(self.job["config"], sort_keys=True)})
        # Until the job ends, a live viewer shows the identity; the file gets the final
        # document only (log_result), not two.
        self._log(JOB_ENTITY, rr.TextDocument(job_document(self.job, None, self.gain_names, self.bounds),
                                              media_type=rr.MediaType.MARKDOWN), static=True, file=False)

    def _styling_and_frames(self) -> list[tuple[str, tuple[Any, ...]]]:
        """The static entities made of the gains, bounds and saturation only, with their
        archetypes: the series' styling, and each gain plane's flip and frame."""
        labels, colors = zip(*TRAJECTORY_SERIES.values(), strict=True)
        # Min/max aggregation: a pixel column of the plot spans the extremes of its samples
        # (the viewer's default averages them, which hid the peaks and the saturation).
        entities: list[tuple[str, tuple[Any, ...]]] = [(TRAJECTORY_ENTITY, (rr.SeriesLines(
            names=list(labels), colors=list(colors),
            widths=[1.0 if key == "u_demand" else 1.5 for key in TRAJECTORY_SERIES],
            aggregation_policy=rr.components.AggregationPolicy.MinMax),))]
        if self.u_max is not None:
            entities.append((U_LIMITS_ENTITY, (rr.SeriesLines(
                names=[f"+u_max = {self.u_max:g} V", f"-u_max = {-self.u_max:g} V"], colors=[GREY, GREY],
                widths=[1.0, 1.0], visible_series=[True, True]),)))
        names, colors, widths = zip(*LOG_COST_SERIES, strict=True)
        entities.append((LOG_COST_ENTITY, (rr.SeriesLines(
            names=[f"log10 {n} SSE" for n in names], colors=list(colors), widths=list(widths)),)))
        entities.append((GAIN_FRACTION_ENTITY, (rr.SeriesLines(
            names=[f"{g} in [{_number(lo)}, {_number(hi)}]" for g, (lo, hi) in zip(self.gain_names, self.bounds)],
            colors=[_GAIN_COLORS[i % len(_GAIN_COLORS)] for i in range(len(self.gain_names))],
            widths=2.0),)))
        for pair in self._pairs:
            entities.extend(self._plane_frame(pair))
        return entities

    def _plane_frame(self, pair: tuple[int, int]) -> list[tuple[str, tuple[Any, ...]]]:
        """A gain plane's flip (larger gains up), and its frame: the unit square, a light
        grid, ticks, and the real gain values at the ticks (one entity, one chunk)."""
        plane = _plane_entity(self.gain_names, pair)
        square = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
        ticks = [[[f, 0], [f, -0.02]] for f in _TICKS] + [[[0, f], [-0.02, f]] for f in _TICKS]
        grid = [[[f, 0], [f, 1]] for f in _TICKS[1:-1]] + [[[0, f], [1, f]] for f in _TICKS[1:-1]]
        a, b = pair
        values = [[lo + f * (hi - lo) for f in _TICKS] for lo, hi in self.bounds[[a, b]]]
        # Rerun draws a label below its point: the x labels under the ticks, the y labels
        # left of the square, raised to sit level with their tick. The ends name the gain.
        positions = [[f, -0.03] for f in _TICKS] + [[-0.085, f + 0.02] for f in _TICKS]
        labels = [f"{self.gain_names[g]}={_number(v)}" if i in (0, len(_TICKS) - 1) else _number(v)
                  for g, column in zip(pair, values) for i, v in enumerate(column)]
        return [(plane, (rr.Transform3D(translation=[0.0, 1.0, 0.0], scale=[1.0, -1.0, 1.0]),)),
                (f"{plane}/frame", (
                    rr.LineStrips2D([square, *ticks, *grid],
                                    colors=[GREY] * (1 + len(ticks)) + [_GRID_RGB] * len(grid),
                                    radii=[_LINE_RADIUS] * (1 + len(ticks)) + [_GRID_RADIUS] * len(grid),
                                    draw_order=0.0),
                    rr.Points2D(positions, labels=labels, show_labels=True, radii=0.0, colors=GREY)))]

    def log_iteration(
        self, iteration: int, positions: np.ndarray, costs: np.ndarray, best_cost: float,
        *, population: bool = True,
    ) -> None:
        """Log one optimiser iteration on the ``iteration`` sequence timeline.

        Parameters
        ----------
        iteration : int
            Iteration index (1-based as :func:`eha.optim.minimize` counts, or 0-based).
        positions : numpy.ndarray
            Shape ``(n, d)`` particle positions in gain space (gain units).
        costs : numpy.ndarray
            Shape ``(n,)`` cost (SSE, cm^2) of each particle; ``inf``/``nan`` marks a diverged
            simulation.
        best_cost : float
            Best-so-far cost (SSE, cm^2). A non-finite value is logged as NaN (a gap).
        population : bool
            Also log the particles in the gain planes (the costs and best gains always are).
        """
        self._raise_write_error()
        positions = np.asarray(positions, dtype=float)
        costs = np.asarray(costs, dtype=float).reshape(-1)
        if positions.ndim != 2 or positions.shape[1] != len(self.gain_names):
            raise ValueError(
                f"positions must have shape (n, {len(self.gain_names)}), got {positions.shape}"
            )
        if len(costs) != len(positions):
            raise ValueError(f"{len(costs)} costs for {len(positions)} positions")
        finite = costs[np.isfinite(costs)]
        self._update_best(positions, costs)
        self._log_step(int(iteration), float(best_cost),
                       float(finite.min()) if finite.size else math.nan,
                       # np.median's value (the middle one, or the mean of the two), at a tenth of its cost
                       float(statistics.median(finite.tolist())) if finite.size else math.nan,
                       self._best_position, (positions, costs) if population else None)

    def _update_best(self, positions: np.ndarray, costs: np.ndarray) -> None:
        finite = np.isfinite(costs)
        if finite.any():
            i = int(np.argmin(np.where(finite, costs, np.inf)))
            if costs[i] <= self._best_cost:
                self._best_cost = float(costs[i])
                self._best_position = positions[i].copy()

    def _log_step(self, iteration: int, best_cost: float, cost_min: float, cost_median: float,
                  best_position: np.ndarray | None,
                  population: tuple[np.ndarray, np.ndarray] | None) -> None:
        """One iteration's entities (also what :func:`rebuild_recording` replays), buffered:
        :meth:`_flush_steps` sends :data:`ITERATION_BATCH` of them at a time (every one at
        once while a live viewer watches)."""
        values = np.array([best_cost, cost_min, cost_median], dtype=float)
        logs = np.log10(values, out=np.full(3, np.nan), where=np.isfinite(values) & (values > 0))
        best = None if best_position is None else np.asarray(best_position, dtype=float)
        particles = None
        if population is not None:
            positions, costs = population
            # Non-finite or out-of-box positions would fall off the unit square.
            pts = np.minimum(np.maximum(positions, self.bounds[:, 0]), self.bounds[:, 1])  # np.clip's, faster
            keep = np.isfinite(pts).all(axis=1)
            particles = (pts[keep], costs[keep])
        self._steps.append(_Step(iteration, best_cost if np.isfinite(best_cost) else np.nan, logs, best, best_cost,
                                 particles))
        self._buffered_particles += 0 if particles is None else len(particles[1])
        if (len(self._steps) >= ITERATION_BATCH or self._buffered_particles >= PARTICLE_BATCH
                or self._live is not None):
            self._flush_steps()

    def _flush_steps(self) -> None:
        """Send the buffered iterations, one ``send_columns`` per entity on the ``iteration``
        timeline: the best-so-far SSE (cm^2, as the job's history has it) and the log10 of
        it and of the population's min and median (NaN where not finite); the best-so-far
        gains as fractions of the box, and a square around them in each plane (labelled with
        their values); the particles in each gain plane, as fractions of the box, coloured
        by log cost."""
        steps, self._steps, self._buffered_particles = self._steps, [], 0
        if not steps:
            return
        at = [rr.TimeColumn(ITERATION_TIMELINE, sequence=[s.iteration for s in steps])]
        self._send_columns(BEST_COST_ENTITY, at, rr.Scalars.columns(scalars=[s.best_cost for s in steps]))
        self._send_columns(LOG_COST_ENTITY, at, rr.Scalars.columns(
            scalars=np.concatenate([s.logs for s in steps])).partition([len(LOG_COST_SERIES)] * len(steps)))
        with_best = [s for s in steps if s.best is not None]
        if with_best:
            at_best = [rr.TimeColumn(ITERATION_TIMELINE, sequence=[s.iteration for s in with_best])]
            frac = self._fractions(np.array([s.best for s in with_best]))
            self._send_columns(GAIN_FRACTION_ENTITY, at_best, rr.Scalars.columns(
                scalars=frac.reshape(-1)).partition([len(self.gain_names)] * len(with_best)))
            n = len(with_best)
            for a, b in self._pairs:
                labels = [f"best so far: {self.gain_names[a]}={_number(s.best[a])}, "
                          f"{self.gain_names[b]}={_number(s.best[b])}, SSE={s.label_cost:.6g}" for s in with_best]
                self._send_columns(f"{_plane_entity(self.gain_names, (a, b))}/best", at_best, rr.Boxes2D.columns(
                    centers=frac[:, [a, b]], half_sizes=np.full((n, 2), _BEST_HALF_SIZE), colors=[BEST_RGB] * n,
                    radii=[-1.5] * n, labels=labels, show_labels=[False] * n, draw_order=[20.0] * n))
        with_particles = [s for s in steps if s.particles is not None]
        if with_particles:
            at_particles = [rr.TimeColumn(ITERATION_TIMELINE, sequence=[s.iteration for s in with_particles])]
            pts = np.concatenate([s.particles[0] for s in with_particles]).reshape(-1, len(self.gain_names))
            costs = np.concatenate([s.particles[1] for s in with_particles])
            lengths = [len(s.particles[1]) for s in with_particles]
            frac = self._fractions(pts)
            colors = cost_colors(costs, lengths)  # per population
            n, d = len(with_particles), len(self.gain_names)
            # each value formatted once (as _number does), not once per plane it appears in
            gains_text = list(map(format, pts.reshape(-1).tolist(), itertools.repeat(",.6g")))
            costs_text = list(map(format, costs.tolist(), itertools.repeat(".6g")))
            for a, b in self._pairs:
                ga, gb = self.gain_names[a], self.gain_names[b]
                labels = [f"{ga}={x}, {gb}={y}, SSE={c}"
                          for x, y, c in zip(gains_text[a::d], gains_text[b::d], costs_text)]
                self._send_columns(_plane_entity(self.gain_names, (a, b)), at_particles, [
                    *rr.Points2D.columns(positions=frac[:, [a, b]], colors=colors, labels=labels).partition(lengths),
                    *rr.Points2D.columns(radii=[_PARTICLE_RADIUS] * n, show_labels=[False] * n,
                                         draw_order=[10.0] * n)])

    def log_record(self, record: OptimiserRecord) -> None:
        """Log again, iteration by iteration, the optimiser's progress another recording holds
        (:func:`read_optimiser_record`): the best-so-far SSE and gains and the population's
        min and median as they are, the populations' positions (box fractions or gain units)
        in this recorder's box."""
        self._raise_write_error()
        for k, iteration in enumerate(record.iterations):
            population = record.population.get(int(iteration))
            best = record.best_gains[k]
            if record.fractions:
                best = self._gains(best)
                if population is not None:
                    population = (self._gains(population[0]), population[1])
            self._log_step(int(iteration), float(record.best_cost[k]), float(record.cost_min[k]),
                           float(record.cost_median[k]), None if np.isnan(best).all() else best, population)
        self._flush_steps()

    def log_trajectory(self, columns: Mapping[str, np.ndarray], *,
                       rel_tol: float = TRAJECTORY_REL_TOL) -> None:
        """Log the closed-loop trajectory on the ``sim_time`` timeline, thinned, and the
        +-u_max lines over its span.

        The signals are logged to :data:`TRAJECTORY_ENTITY` as one batch per sample, in the
        order of :data:`TRAJECTORY_SERIES` (NaN for a signal not given), rounded to float32 as
        ``trajectory.parquet`` stores them, at the samples :func:`thin_indices` keeps for all
        of them: each within ``rel_tol`` times its range (max - min of its finite values) of
        every sample. :func:`recorded_trajectory` reads them back by name.

        Parameters
        ----------
        columns : Mapping[str, numpy.ndarray]
            Must contain ``"t"`` (simulation time, s). Any of ``r`` (cm), ``x1`` (cm),
            ``e`` (cm), ``x2`` (cm/s), ``x3`` (N/cm^2), ``u`` (V), ``u_demand`` (V), ``S``,
            ``z`` (cm s); other keys are ignored.
        rel_tol : float
            Largest deviation of the recorded polylines from the samples, as a fraction of each
            signal's range; 0 keeps every sample that is not on a line with its neighbours.
        """
        self._raise_write_error()
        self._flush_steps()
        if "t" not in columns:
            raise KeyError("trajectory columns must include 't' (simulation time, s)")
        t = np.asarray(columns["t"], dtype=float)
        given = [key for key in TRAJECTORY_SERIES if key in columns]
        values = np.full((t.size, len(TRAJECTORY_SERIES)), np.nan)
        tols = []
        for key in given:
            column = np.asarray(columns[key], dtype=float)
            if column.shape != t.shape:
                raise ValueError(f"column {key!r} has shape {column.shape}, t has {t.shape}")
            column = as_float32(column)
            values[:, list(TRAJECTORY_SERIES).index(key)] = column
            finite = column[np.isfinite(column)]
            tols.append(rel_tol * float(finite.max() - finite.min()) if finite.size else 0.0)
        if t.size == 0:
            keep = np.arange(0)
        elif given:
            index = [list(TRAJECTORY_SERIES).index(key) for key in given]
            keep = thin_indices(t, values[:, index], tols)
        else:
            keep = np.array([0, t.size - 1]) if t.size > 1 else np.array([0])
        # Duration in integer nanoseconds so that 1 ms samples are exact on read-back.
        ns = np.rint(t[keep] * 1e9).astype("timedelta64[ns]")
        batch = rr.Scalars.columns(scalars=values[keep].reshape(-1)).partition(
            np.full(keep.size, len(TRAJECTORY_SERIES)))
        self._send_columns(TRAJECTORY_ENTITY, [rr.TimeColumn(SIM_TIMELINE, duration=ns)], batch)
        if self.u_max is not None and keep.size:
            ends = ns[[0, -1]]
            self._send_columns(U_LIMITS_ENTITY, [rr.TimeColumn(SIM_TIMELINE, duration=ends)],
                               rr.Scalars.columns(scalars=[self.u_max, -self.u_max] * 2).partition([2, 2]))

    def log_result(self, *, best_gains: Mapping[str, float], best_sse: float,
                   nominal_sse: float | None = None, metrics: Mapping[str, float] | None = None,
                   evaluations: int | None = None, diverged: int | None = None,
                   bound_limited: Sequence[str] | None = None) -> None:
        """Log what the job found: the ``job`` document, the ``result`` recording property,
        and cross-hairs through the best gains in each plane.

        Parameters
        ----------
        best_gains : Mapping[str, float]
            The best gains, gain units.
        best_sse : float
            Their cost, the tuning objective (SSE, cm^2).
        nominal_sse : float, optional
            Their SSE on the nominal plant (cm^2).
        metrics : Mapping[str, float], optional
            The best run's metrics (``eha.compute_metrics``).
        evaluations, diverged : int, optional
            Objective evaluations, and how many of them diverged.
        bound_limited : Sequence[str], optional
            The gains on a bound (``pipeline.validation.bound_limited``); by default those
            within 1e-3 of the box's width from one.
        """
        self._raise_write_error()
        self._flush_steps()
        # Numbers as floats (and counts as ints), so that a field keeps its type from job to job.
        metrics = {k: float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v
                   for k, v in (metrics or {}).items()}
        outcome = {"best_gains": {k: float(v) for k, v in best_gains.items()}, "best_sse": float(best_sse),
                   "nominal_sse": None if nominal_sse is None else float(nominal_sse), "metrics": metrics,
                   "evaluations": None if evaluations is None else int(evaluations),
                   "diverged": None if diverged is None else int(diverged),
                   "bound_limited": None if bound_limited is None else list(bound_limited)}
        self._send_property("result", {
            "best_sse": outcome["best_sse"], "nominal_sse": outcome["nominal_sse"],
            "evaluations": outcome["evaluations"], "diverged_evaluations": outcome["diverged"],
            "bound_limited": json.dumps(outcome["bound_limited"]),
            **_flat({"best_gains": {name: float(best_gains[name]) for name in self.gain_names if name in best_gains},
                     "metrics": outcome["metrics"]})})
        self._log(JOB_ENTITY, rr.TextDocument(job_document(self.job, outcome, self.gain_names, self.bounds),
                                              media_type=rr.MediaType.MARKDOWN), static=True)
        if not all(name in best_gains for name in self.gain_names):
            return
        frac = self._fractions(np.array([float(best_gains[name]) for name in self.gain_names]))
        for a, b in self._pairs:
            self._log(f"{_plane_entity(self.gain_names, (a, b))}/final_best", rr.LineStrips2D(
                [[[frac[a], -0.02], [frac[a], 1.02]], [[-0.02, frac[b]], [1.02, frac[b]]]],
                colors=[(*BEST_RGB, 170)], radii=_LINE_RADIUS, draw_order=5.0), static=True)

    # -- finishing -------------------------------------------------------------------------
    def _raise_write_error(self) -> None:
        """Raise the copy thread's write error, if it had one, as an error about ``path``."""
        err = self._drain.error if self._drain is not None else None
        if err is None:
            return
        if isinstance(err, OSError) and err.errno is not None:
            raise OSError(err.errno, f"{err.strerror} (writing the recording {self.path})") from err
        raise RecordingError(f"writing the recording {self.path} failed: {err!r}") from err

    def _finish(self) -> None:
        """Flush the stream, copy its last bytes and make the temporary file durable."""
        self._raise_write_error()
        self._flush_steps()
        try:
            self._rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - rerun raises a plain Exception on timeout
            raise RecordingError(
                f"the Rerun stream for {self.path} did not flush within {FLUSH_TIMEOUT_S:g} s: {exc}"
            ) from exc
        # Ends the file sink: its writer thread writes the footer and closes the pipe.
        self._rec.disconnect()
        if not self._drain.finish(FLUSH_TIMEOUT_S):
            raise RecordingError(
                f"the last bytes of the Rerun stream for {self.path} did not arrive within "
                f"{FLUSH_TIMEOUT_S:g} s"
            )
        self._raise_write_error()
        out, self._out = self._out, None
        try:
            out.flush()
            if self._durable_here:  # else the finisher's fsync
                os.fsync(out.fileno())
        except OSError as exc:
            raise OSError(exc.errno, f"{exc.strerror} (writing the recording {self.path})") from exc
        finally:
            out.close()
        if not _has_footer(self._tmp):
            raise RecordingError(f"the Rerun stream for {self.path} ended without its footer")

    def _close_live(self) -> None:
        """Hand the live stream's last data to the viewer (at most :data:`LIVE_FLUSH_TIMEOUT_S`)
        and end it; never raises."""
        live, self._live = self._live, None
        if live is None:
            return
        try:
            live.flush(timeout_sec=LIVE_FLUSH_TIMEOUT_S)
        except Exception as exc:  # noqa: BLE001 - the live view is best effort
            log.warning("the live Rerun viewer did not take the end of %s: %s", self.recording_name, exc)
        with contextlib.suppress(Exception):
            live.disconnect()

    def _shutdown_quietly(self) -> None:
        """End the stream and the copy thread, dropping what is left; never raises, never blocks
        for more than :data:`FLUSH_TIMEOUT_S`."""
        if self._drain is not None:
            self._drain.discard()
        if self._rec is not None:
            with contextlib.suppress(Exception):
                self._rec.disconnect()
        if self._drain is not None:
            self._drain.finish(FLUSH_TIMEOUT_S)
        if self._out is not None:
            with contextlib.suppress(OSError):
                self._out.close()
            self._out = None
        self._close_live()

    def close(self) -> None:
        """Flush the stream and atomically move the recording onto ``path`` (or hand that to
        the recorder's ``finish``). Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish()
        except BaseException as exc:
            self._shutdown_quietly()
            # atomic_path removes the temporary file when it sees the exception.
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._stack.close()
        self._close_live()

    def _abort(
        self,
        exc_type: type[BaseException],
        exc: BaseException | None,
        tb: types.TracebackType | None,
    ) -> None:
        """Drop the temporary file and leave ``path`` untouched."""
        if self._closed:
            return
        self._closed = True
        self._shutdown_quietly()
        # atomic_path removes the temporary file when it sees the exception.
        self._stack.__exit__(exc_type, exc, tb)


# -- reading -------------------------------------------------------------------------------
_DROP_COLUMNS = {"rerun.controls.RowId", "log_time", "log_tick"}


def _to_numpy_cell(cell: object) -> object:
    """Turn one component cell (a list, possibly of fixed-size lists) into a numpy array."""
    if not isinstance(cell, (list, tuple, np.ndarray)):
        return None
    try:
        arr = np.asarray(list(cell))
    except ValueError:  # ragged (the strips of a LineStrips2D): an array of arrays
        arr = np.empty(len(cell), dtype=object)
        arr[:] = [np.asarray(x) for x in cell]
        return arr
    if arr.dtype == object and len(arr):
        arr = np.stack([np.asarray(x) for x in arr])
    return arr


def _chunk_frame(batch: pa.RecordBatch) -> pd.DataFrame:
    keep = [name for name in batch.schema.names if name not in _DROP_COLUMNS]
    return batch.select(keep).to_pandas()


def _tidy_entity(frames: list[pd.DataFrame]) -> pd.DataFrame:
    df = pd.concat(frames, ignore_index=True, sort=False)
    index_cols = [c for c in (ITERATION_TIMELINE, SIM_TIMELINE) if c in df.columns]
    if index_cols:
        df = df.sort_values(index_cols, kind="stable", ignore_index=True)
    for col in df.columns:
        if col in index_cols:
            continue
        cells = [_to_numpy_cell(c) for c in df[col]]
        if all(c is not None and c.ndim == 1 and c.size == 1 for c in cells):
            # One value per row (e.g. Scalars): expose it as a plain float/str column.
            df[col] = [c[0].item() for c in cells]
        else:
            df[col] = pd.Series(cells, index=df.index, dtype=object)
    return df


def _require_complete(path: str | Path) -> Path:
    """``path`` as a Path, once it holds a complete recording: FileNotFoundError if there is
    no file, RecordingError naming it and the reason if it is not complete."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, "no such recording", str(path))
    problem = _footer_problem(path)
    if problem is not None:
        raise RecordingError(f"{path} is not a complete Rerun recording ({problem})")
    return path


def _footer_problem(path: Path) -> str | None:
    """Why ``path`` does not end with a valid Rerun footer, or None when it does.

    A finished stream's last bytes are its footer (``save`` writes one, and so does
    :class:`JobRecorder`), so a file cut short anywhere has none, even when it was cut between
    two messages and would otherwise read back as a shorter recording.
    """
    if path.stat().st_size == 0:
        return "the file is empty"
    try:
        if rerun_bindings.check_for_rrd_footer(str(path)):
            return None
    except Exception as exc:  # noqa: BLE001 - rerun reports a bad footer as a plain error
        return _rerun_reason(path, exc)
    # No footer: let the reader say what else is wrong (not an .rrd, a message cut in two).
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # its "legacy RRD without footer" warning
            RrdReader(path)
    except Exception as exc:  # noqa: BLE001
        return _rerun_reason(path, exc)
    return "no footer at the end: the file was cut short or never finished"


def _has_footer(path: Path) -> bool:
    return _footer_problem(path) is None


def _rerun_reason(path: Path, exc: BaseException) -> str:
    """Rerun's message for ``exc``, without the ``Failed to read RRD file at <path>:`` prefix."""
    text = str(exc).strip() or type(exc).__name__
    prefix = f"Failed to read RRD file at {path}:"
    return text[len(prefix):].strip() if text.startswith(prefix) else text


def _read_entities(path: Path, content: Sequence[str] | None = None) -> dict[str, pd.DataFrame]:
    """:func:`read_recording` of a complete ``path``, optionally of the entities matching
    ``content`` (Rerun entity path filters) only."""
    batches: list[tuple[str, bool, pa.RecordBatch]] = []
    try:
        reader = RrdReader(path)
        stream = reader.stream() if content is None else reader.stream().filter(content=list(content))
        for chunk in stream:
            entity = chunk.entity_path.lstrip("/")
            if entity.startswith("__") or chunk.is_empty:
                continue
            batches.append((entity, chunk.is_static, chunk.to_record_batch()))
    except (RuntimeError, ValueError) as exc:
        raise RecordingError(
            f"{path} is not a complete Rerun recording ({_rerun_reason(path, exc)})"
        ) from exc
    temporal: dict[str, list[pd.DataFrame]] = {}
    static: dict[str, list[pd.DataFrame]] = {}
    for entity, is_static, batch in batches:
        target = static if is_static else temporal
        target.setdefault(entity, []).append(_chunk_frame(batch))
    for entity, parts in static.items():
        temporal.setdefault(entity, parts)
    return {entity: _tidy_entity(parts) for entity, parts in sorted(temporal.items())}


def read_recording(path: str | Path) -> dict[str, pd.DataFrame]:
    """Read a recording back with Rerun's own reader (``rerun.chunk.RrdReader``).

    Parameters
    ----------
    path : str or os.PathLike
        An ``.rrd`` file written by :class:`JobRecorder`.

    Returns
    -------
    dict[str, pandas.DataFrame]
        Entity path (without the leading ``/``, e.g. ``"optimiser/best_cost"``) -> its logged
        rows, sorted by time. Index columns are ``iteration`` (int) and/or ``sim_time``
        (``timedelta64[ns]``); component columns keep Rerun's names (``"Scalars:scalars"`` as
        floats, or arrays for a batch, ``"Points2D:positions"`` as ``(n, 2)`` arrays,
        ``"TextDocument:text"``, ...). An entity with time-indexed data lists only those rows
        (its static styling, such as series names and colours, is left out); a static-only
        entity (the ``job`` document, a plane's ``frame``) lists its static rows. Rerun's
        internal ``__properties`` entities (:func:`read_properties`) and the row-id column
        are left out.

    Raises
    ------
    FileNotFoundError
        If there is no file at ``path``.
    RecordingError
        If the file is not a complete Rerun recording (empty, cut short, without its footer,
        corrupt or not an ``.rrd`` at all); the message names the file and Rerun's reason.
    """
    return _read_entities(_require_complete(path))


def read_properties(path: str | Path) -> dict[str, dict[str, Any]]:
    """The recording properties of a recording: property name (``job``, ``result``,
    ``settings``; ``RecordingInfo`` for Rerun's own name and start time) -> field -> value
    (a number, string or boolean, or a list for a list).

    Raises
    ------
    FileNotFoundError, RecordingError
        When ``path`` is missing or not a complete recording (as :func:`read_recording`).
    """
    path = _require_complete(path)
    out: dict[str, dict[str, Any]] = {}
    try:
        for chunk in RrdReader(path).stream().filter(content=["/__properties/**"]):
            name = chunk.entity_path.strip("/").removeprefix("__properties").strip("/")
            for column, cells in chunk.to_record_batch().to_pydict().items():
                if column == "rerun.controls.RowId" or not cells or cells[-1] is None:
                    continue
                value = cells[-1]
                field = column
                if not name:  # Rerun's own: RecordingInfo:name, RecordingInfo:start_time
                    group, _, field = column.partition(":")
                    target = out.setdefault(group, {})
                else:
                    target = out.setdefault(name, {})
                target[field] = value[0] if isinstance(value, list) and len(value) == 1 else value
    except (RuntimeError, ValueError) as exc:
        raise RecordingError(
            f"{path} is not a complete Rerun recording ({_rerun_reason(path, exc)})"
        ) from exc
    return out


def _sim_seconds(df: pd.DataFrame) -> np.ndarray:
    return df[SIM_TIMELINE].to_numpy().astype("timedelta64[ns]").astype(np.int64) * 1e-9


def recorded_trajectory(recording: str | Path | Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The trajectory of a recording (a path, or what :func:`read_recording` returned) as a
    DataFrame: ``t`` (s) and one column per signal of :data:`TRAJECTORY_SERIES`, a row per
    recorded (kept) sample. Recordings of the earlier formats are read too (format 2: one
    batch without u_demand and z; format 1: a signal per entity, every sample); a signal a
    recording lacks is NaN.
    """
    data = read_recording(recording) if isinstance(recording, (str, Path)) else recording
    if TRAJECTORY_ENTITY in data and "Scalars:scalars" in data[TRAJECTORY_ENTITY]:
        df = data[TRAJECTORY_ENTITY]
        rows = [np.asarray(v, dtype=float).reshape(-1) for v in df["Scalars:scalars"]]
        width = len(rows[0]) if rows else len(TRAJECTORY_SERIES)
        keys = list(TRAJECTORY_SERIES) if width == len(TRAJECTORY_SERIES) else list(FORMAT2_SERIES)
        values = np.vstack(rows) if rows else np.empty((0, width))
        out = pd.DataFrame({"t": _sim_seconds(df)})
        for key in TRAJECTORY_SERIES:
            out[key] = values[:, keys.index(key)] if key in keys else np.nan
        return out
    earlier = {"r": "trajectory/position/reference", "x1": "trajectory/position/x1", "e": "trajectory/error",
               "x2": "trajectory/velocity", "x3": "trajectory/pressure", "u": "trajectory/control",
               "S": "trajectory/sliding"}
    series = {}
    for key, entity in earlier.items():
        if entity in data:
            df = data[entity]
            index = df[SIM_TIMELINE].to_numpy().astype("timedelta64[ns]").astype(np.int64)
            series[key] = pd.Series(df["Scalars:scalars"].to_numpy(dtype=float), index=index)
    frame = pd.DataFrame(series).sort_index()
    out = pd.DataFrame({"t": frame.index.to_numpy() * 1e-9})
    for key in TRAJECTORY_SERIES:
        out[key] = frame[key].to_numpy() if key in frame else np.nan
    return out


@dataclasses.dataclass(frozen=True)
class OptimiserRecord:
    """What a recording holds of the optimiser (:func:`read_optimiser_record`), one entry
    per logged iteration; what :func:`rebuild_recording` logs again.

    Attributes
    ----------
    recording_id : str or None
        The recording's id.
    gain_names : tuple of str
        The gains, in order.
    iterations : numpy.ndarray
        Shape ``(k,)`` iteration numbers (int64).
    best_cost : numpy.ndarray
        Shape ``(k,)`` best-so-far SSE (cm^2), NaN where none was finite.
    cost_min, cost_median : numpy.ndarray
        Shape ``(k,)`` the population's min and median finite SSE, NaN where none was finite.
    best_gains : numpy.ndarray
        Shape ``(k, d)`` best-so-far gains, NaN rows before the first finite cost; gain
        units, or box fractions when ``fractions``.
    population : dict
        Iteration -> (positions ``(n, d)``, costs ``(n,)``) of the iterations whose population
        was recorded; positions in gain units, or box fractions when ``fractions``; costs as
        the labels give them (6 significant digits).
    fractions : bool
        Gains and positions are fractions of the search box (format 3) rather than gain
        units (formats 1 and 2).
    """

    recording_id: str | None
    gain_names: tuple[str, ...]
    iterations: np.ndarray
    best_cost: np.ndarray
    cost_min: np.ndarray
    cost_median: np.ndarray
    best_gains: np.ndarray
    population: dict[int, tuple[np.ndarray, np.ndarray]]
    fractions: bool


def _scalars_at(frames: Mapping[str, pd.DataFrame], entity: str, iterations: np.ndarray,
                width: int = 1) -> np.ndarray:
    """An entity's batch of ``width`` scalars per iteration, shape ``(k, width)``; NaN rows
    where it has none."""
    out = np.full((len(iterations), width), np.nan)
    df = frames.get(entity)
    if df is None or "Scalars:scalars" not in df or ITERATION_TIMELINE not in df:
        return out
    where = {int(it): i for i, it in enumerate(iterations)}
    for it, value in zip(df[ITERATION_TIMELINE], df["Scalars:scalars"], strict=True):
        values = np.asarray(value, dtype=float).reshape(-1)
        if int(it) in where and values.size == width:
            out[where[int(it)]] = values
    return out


def _label_cost(label: object) -> float:
    match = _SSE_LABEL.search(str(label))
    try:
        return float(match.group(1)) if match else math.nan
    except ValueError:
        return math.nan


def _populations(frames: Mapping[str, pd.DataFrame],
                 names: tuple[str, ...]) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """Each iteration's population, put together from its gain planes (positions as they are
    stored, costs from the labels); an iteration that not every plane has is left out."""
    population: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    planes = [(pair, frames.get(_plane_entity(names, pair))) for pair in _gain_pairs(names)]
    if not planes or not all(df is not None and "Points2D:positions" in df for _, df in planes):
        return population
    rows = [{int(it): i for i, it in enumerate(df[ITERATION_TIMELINE])} for _, df in planes]
    for it in rows[0]:
        cells = [np.asarray(df["Points2D:positions"].iloc[r[it]], dtype=float).reshape(-1, 2)
                 if it in r else None for (_, df), r in zip(planes, rows, strict=True)]
        if any(c is None or len(c) != len(cells[0]) for c in cells):
            continue
        positions = np.full((len(cells[0]), len(names)), np.nan)
        for ((a, b), _), cell in zip(planes, cells, strict=True):
            positions[:, a], positions[:, b] = cell[:, 0], cell[:, 1]
        first = planes[0][1]
        labels = (np.asarray(first["Points2D:labels"].iloc[rows[0][it]]).reshape(-1)
                  if "Points2D:labels" in first else np.array([]))
        costs = (np.array([_label_cost(x) for x in labels]) if len(labels) == len(positions)
                 else np.full(len(positions), np.nan))
        population[it] = (positions, costs)
    return population


def read_optimiser_record(source: str | Path | Mapping[str, pd.DataFrame],
                          gain_names: Sequence[str]) -> OptimiserRecord:
    """Read the optimiser's progress from a recording of any format (see
    :class:`OptimiserRecord`): the best-so-far SSE, the population's min and median, the
    best-so-far gains and the populations in the gain planes.

    Parameters
    ----------
    source : str, os.PathLike or Mapping
        The recording, or what :func:`read_recording` returned (then without its id).
    gain_names : Sequence[str]
        The job's gains in the recorder's order (which names the gain planes).

    Raises
    ------
    FileNotFoundError, RecordingError
        When ``source`` is missing or not a complete recording (as :func:`read_recording`).
    """
    names = tuple(gain_names)
    if isinstance(source, Mapping):
        stores, frames = [], {e: df for e, df in source.items() if e.startswith("optimiser/")}
    else:
        source = _require_complete(source)
        try:
            stores = RrdReader(source).recordings()
        except (RuntimeError, ValueError) as exc:
            raise RecordingError(
                f"{source} is not a complete Rerun recording ({_rerun_reason(source, exc)})"
            ) from exc
        frames = _read_entities(source, content=["/optimiser/**"])
    best = frames.get(BEST_COST_ENTITY)
    iterations = (np.array([], dtype=np.int64) if best is None or ITERATION_TIMELINE not in best
                  else best[ITERATION_TIMELINE].to_numpy(dtype=np.int64))
    fractions = LOG_COST_ENTITY in frames
    if fractions:  # format 3: the min and median as log10, the best gains as box fractions
        logs = _scalars_at(frames, LOG_COST_ENTITY, iterations, len(LOG_COST_SERIES))
        cost_min, cost_median = 10.0 ** logs[:, 1], 10.0 ** logs[:, 2]
        gains = _scalars_at(frames, GAIN_FRACTION_ENTITY, iterations, len(names))
    else:
        cost_min = _scalars_at(frames, f"{ITERATION_COST_ENTITY}/min", iterations)[:, 0]
        cost_median = _scalars_at(frames, f"{ITERATION_COST_ENTITY}/median", iterations)[:, 0]
        gains = (np.column_stack([_scalars_at(frames, f"{BEST_GAINS_ENTITY}/{g}", iterations)[:, 0] for g in names])
                 if names else np.empty((len(iterations), 0)))
    return OptimiserRecord(
        recording_id=stores[0].recording_id if stores else None, gain_names=names, iterations=iterations,
        best_cost=_scalars_at(frames, BEST_COST_ENTITY, iterations)[:, 0], cost_min=cost_min,
        cost_median=cost_median, best_gains=gains, population=_populations(frames, names), fractions=fractions)


def job_from_result(result: Mapping[str, Any], name: str) -> dict[str, Any]:
    """A job's identity (``JobRecorder(job=...)``) from its ``result.json``."""
    job = {key: result[key] for key in _IDENTITY_KEYS if key in result}
    job["name"] = name
    if isinstance(result.get("config"), Mapping):
        job["config"] = result["config"]
    return job


def outcome_from_result(result: Mapping[str, Any]) -> dict[str, Any] | None:
    """What :meth:`JobRecorder.log_result` takes, from a finished ``result.json`` (None for
    a result without best gains)."""
    if not isinstance(result.get("best_gains"), Mapping) or result.get("best_sse") is None:
        return None
    return {"best_gains": result["best_gains"], "best_sse": result["best_sse"],
            "nominal_sse": result.get("nominal_sse"), "metrics": result.get("metrics"),
            "evaluations": result.get("evaluations"), "diverged": result.get("diverged_evaluations"),
            "bound_limited": result.get("bound_limited")}


def _u_max_of(result: Mapping[str, Any] | None) -> float | None:
    plant = ((result or {}).get("config") or {}).get("plant") or {}
    value = plant.get("u_max") if isinstance(plant, Mapping) else None
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def rebuild_recording(
    source: str | Path | OptimiserRecord,
    path: str | Path,
    *,
    trajectory: Mapping[str, np.ndarray],
    gain_names: Sequence[str],
    bounds: np.ndarray,
    recording_name: str,
    result: Mapping[str, Any] | None = None,
    rel_tol: float = TRAJECTORY_REL_TOL,
) -> None:
    """Write at ``path`` the recording :class:`JobRecorder` writes today, from ``source``, a
    recording of the same job in an earlier format (or what :func:`read_optimiser_record`
    read from it).

    The optimiser's series are logged again in today's layout, iteration by iteration, with
    the values the source holds (the best-so-far SSE and gains exactly; the population's
    positions normalised with ``bounds``, its costs as its labels give them); the trajectory
    is logged from ``trajectory`` (the job's full-rate samples, e.g. its
    ``trajectory.parquet``), thinned; with ``result`` (the job's ``result.json``), the job's
    identity, document and properties and the +-u_max lines of its plant. The recording keeps
    its id. ``path`` is written atomically, as by :class:`JobRecorder`; ``source`` may be
    ``path``.

    Raises
    ------
    FileNotFoundError, RecordingError
        When ``source`` is missing or not a complete recording (as :func:`read_recording`),
        or the new recording cannot be finished (:class:`JobRecorder`).
    """
    record = (source if isinstance(source, OptimiserRecord)
              else read_optimiser_record(source, gain_names))
    with JobRecorder(path, recording_name=recording_name, gain_names=gain_names, bounds=bounds,
                     recording_id=record.recording_id, u_max=_u_max_of(result),
                     job=None if result is None else job_from_result(result, recording_name)) as rec:
        rec.log_record(record)
        rec.log_trajectory(trajectory, rel_tol=rel_tol)
        if result is not None and (outcome := outcome_from_result(result)) is not None:
            rec.log_result(**outcome)
