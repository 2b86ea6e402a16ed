"""Rerun recordings of one tuning job: the optimiser's progress and the best closed-loop run.

A :class:`JobRecorder` streams everything straight into an ``.rrd`` file sink: each
iteration's population is logged and forgotten, so memory stays bounded by Rerun's chunk
batcher, not by the number of iterations or particles. The file is written beside its target
and renamed onto it only when the recorder closes cleanly, so a crashed job never leaves a
half-written ``recording.rrd``. Open a result with ``rerun path/to/recording.rrd``; the
default blueprint built here lays out the useful panels.

Written against rerun-sdk 0.41 (``rr.Scalars``, ``rr.TimeColumn``,
``RecordingStream.send_columns``, ``rerun.chunk.RrdReader``).
"""

from __future__ import annotations

import contextlib
import types
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from pipeline.io import atomic_path

__all__ = ["APPLICATION_ID", "TRAJECTORY_ENTITIES", "JobRecorder", "read_recording"]

APPLICATION_ID = "eha-smc-tuning"

ITERATION_TIMELINE = "iteration"
SIM_TIMELINE = "sim_time"

#: Trajectory column -> (entity path, legend label, RGB colour).
TRAJECTORY_ENTITIES: dict[str, tuple[str, str, tuple[int, int, int]]] = {
    "r": ("trajectory/position/reference", "reference r [cm]", (128, 128, 128)),
    "x1": ("trajectory/position/x1", "position x1 [cm]", (31, 119, 180)),
    "e": ("trajectory/error", "error e = x1 - r [cm]", (214, 39, 40)),
    "x2": ("trajectory/velocity", "velocity x2 [cm/s]", (44, 160, 44)),
    "x3": ("trajectory/pressure", "load pressure x3 [N/cm^2]", (148, 103, 189)),
    "u": ("trajectory/control", "control u [V]", (255, 127, 14)),
    "S": ("trajectory/sliding", "sliding variable S", (23, 190, 207)),
}

BEST_COST_ENTITY = "optimiser/best_cost"
ITERATION_COST_ENTITY = "optimiser/iteration_cost"
BEST_GAINS_ENTITY = "optimiser/best_gains"
POPULATION_ENTITY = "optimiser/population"

# Colour ramp for population points, low cost (good) -> high cost (bad); diverged particles
# (non-finite cost) get their own colour so they stand out instead of distorting the ramp.
_RAMP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float)
_DIVERGED_RGB = np.array([220, 20, 60], dtype=np.uint8)


def _gain_pairs(gain_names: Sequence[str]) -> list[tuple[int, int]]:
    """Pair consecutive gains, e.g. (c1, c2) and (Q, K); an odd last gain pairs with the first."""
    d = len(gain_names)
    pairs = [(i, i + 1) for i in range(0, d - 1, 2)]
    if d % 2 == 1 and d > 1:
        pairs.append((d - 1, 0))
    return pairs


def _plane_entity(gain_names: Sequence[str], pair: tuple[int, int]) -> str:
    return f"{POPULATION_ENTITY}/{gain_names[pair[0]]}_{gain_names[pair[1]]}"


def cost_colors(costs: np.ndarray) -> np.ndarray:
    """Map costs to RGB colours on a log scale.

    Parameters
    ----------
    costs : numpy.ndarray
        Shape ``(n,)`` costs (SSE, cm^2); may contain ``inf``/``nan`` for diverged runs.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, 3)`` ``uint8`` colours, normalised within this population so the ramp
        always spans the current spread; non-finite costs get a fixed red.
    """
    costs = np.asarray(costs, dtype=float)
    colors = np.tile(_DIVERGED_RGB, (costs.size, 1))
    finite = np.isfinite(costs)
    if not finite.any():
        return colors
    # Log of a non-negative SSE; the floor keeps a zero cost finite.
    logc = np.log10(np.maximum(costs[finite], 1e-300))
    span = logc.max() - logc.min()
    frac = (logc - logc.min()) / span if span > 0 else np.zeros_like(logc)
    pos = frac * (len(_RAMP) - 1)
    lo = np.floor(pos).astype(int).clip(0, len(_RAMP) - 2)
    w = (pos - lo)[:, None]
    colors[finite] = np.rint(_RAMP[lo] * (1 - w) + _RAMP[lo + 1] * w).astype(np.uint8)
    return colors


def default_blueprint(
    gain_names: Sequence[str], bounds: np.ndarray | None = None
) -> rrb.Blueprint:
    """Default viewer layout: closed-loop signals on the left, optimiser progress on the right.

    Parameters
    ----------
    gain_names : Sequence[str]
        Names of the tuned gains, in the column order of the logged positions.
    bounds : numpy.ndarray, optional
        Shape ``(d, 2)`` search bounds ``[lo, hi]`` per gain; fixes the population views'
        visible range to the search box.

    Returns
    -------
    rerun.blueprint.Blueprint
    """
    ent = {k: v[0] for k, v in TRAJECTORY_ENTITIES.items()}
    trajectory = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Position vs reference [cm]",
            origin="trajectory/position",
        ),
        rrb.TimeSeriesView(name="Tracking error [cm]", origin=ent["e"]),
        rrb.TimeSeriesView(name="Control u [V]", origin=ent["u"]),
        rrb.TimeSeriesView(name="Sliding variable S", origin=ent["S"]),
        rrb.Horizontal(
            rrb.TimeSeriesView(name="Velocity x2 [cm/s]", origin=ent["x2"]),
            rrb.TimeSeriesView(name="Load pressure x3 [N/cm^2]", origin=ent["x3"]),
        ),
        name="Best run",
    )
    planes = []
    for pair in _gain_pairs(gain_names):
        kwargs = {}
        if bounds is not None:
            b = np.asarray(bounds, dtype=float)
            kwargs["visual_bounds"] = rrb.VisualBounds2D(
                x_range=[float(b[pair[0], 0]), float(b[pair[0], 1])],
                y_range=[float(b[pair[1], 0]), float(b[pair[1], 1])],
            )
        planes.append(
            rrb.Spatial2DView(
                name=f"Population ({gain_names[pair[0]]}, {gain_names[pair[1]]})",
                origin=_plane_entity(gain_names, pair),
                **kwargs,
            )
        )
    optimiser = rrb.Vertical(
        rrb.TimeSeriesView(
            name="Best SSE vs iteration [cm^2]",
            contents=[f"{BEST_COST_ENTITY}", f"{ITERATION_COST_ENTITY}/**"],
        ),
        rrb.TimeSeriesView(name="Best gains vs iteration", origin=BEST_GAINS_ENTITY),
        rrb.Horizontal(*planes) if planes else rrb.TextDocumentView(origin="/"),
        name="Optimiser",
    )
    return rrb.Blueprint(
        rrb.Horizontal(trajectory, optimiser, column_shares=[3, 2]),
        collapse_panels=False,
    )


class JobRecorder:
    """Stream one tuning job into a Rerun ``.rrd`` file, written atomically.

    Use as a context manager. Nothing is accumulated in Python: every ``log_*`` call hands
    its data to the Rerun sink, so memory does not grow with the number of iterations.

    Parameters
    ----------
    path : str or os.PathLike
        Final location of the recording (``recording.rrd``). It is only created (or replaced)
        by a successful :meth:`close`.
    recording_name : str
        Human-readable recording name shown in the viewer (e.g. the job name).
    gain_names : Sequence[str]
        Names of the tuned gains, matching the columns of the logged positions.
    bounds : numpy.ndarray, optional
        Shape ``(d, 2)`` search bounds ``[lo, hi]`` per gain, in gain units. Population points
        are clipped into them and the search box is drawn in each gain plane.

    Examples
    --------
    >>> with JobRecorder("job/recording.rrd", recording_name="msmc-pso", gain_names=names) as rec:
    ...     rec.log_iteration(0, positions, costs, best_cost=costs.min())
    ...     rec.log_trajectory({"t": t, "r": r, "x1": x1})
    """

    def __init__(
        self,
        path: str | Path,
        *,
        recording_name: str,
        gain_names: Sequence[str],
        bounds: np.ndarray | None = None,
    ) -> None:
        self.path = Path(path)
        self.gain_names = list(gain_names)
        self.bounds = None if bounds is None else np.asarray(bounds, dtype=float).reshape(-1, 2)
        if self.bounds is not None and len(self.bounds) != len(self.gain_names):
            raise ValueError(
                f"bounds has {len(self.bounds)} rows but there are {len(self.gain_names)} gains"
            )
        self._pairs = _gain_pairs(self.gain_names)
        # Running best particle: O(d) state, so best gains can be plotted without keeping
        # the history of populations.
        self._best_cost = np.inf
        self._best_position: np.ndarray | None = None
        self._closed = False

        self._stack = contextlib.ExitStack()
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        try:
            self._rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
            # Wall-clock timelines make files differ between identical runs and add nothing
            # to an offline analysis; the meaningful timelines are iteration and sim_time.
            self._rec.set_log_time_enabled(False)
            self._rec.set_log_tick_enabled(False)
            self._rec.save(self._tmp, default_blueprint(self.gain_names, self.bounds))
            self._rec.send_recording_name(recording_name)
            self._log_static()
        except BaseException:
            self._stack.close()
            raise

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

    # -- logging ---------------------------------------------------------------------------
    def _log_static(self) -> None:
        """Series styling and the search boxes: static, so they apply on every timeline."""
        self._rec.log(
            BEST_COST_ENTITY,
            rr.SeriesLines(names="best-so-far SSE [cm^2]", colors=[(0, 0, 0)]),
            static=True,
        )
        for stat in ("min", "median"):
            self._rec.log(
                f"{ITERATION_COST_ENTITY}/{stat}",
                rr.SeriesPoints(names=f"population {stat} SSE [cm^2]", marker_sizes=2.0),
                static=True,
            )
        for name in self.gain_names:
            self._rec.log(f"{BEST_GAINS_ENTITY}/{name}", rr.SeriesLines(names=name), static=True)
        if self.bounds is None:
            return
        for pair in self._pairs:
            lo = self.bounds[list(pair), 0]
            hi = self.bounds[list(pair), 1]
            self._rec.log(
                f"{_plane_entity(self.gain_names, pair)}/bounds",
                rr.Boxes2D(mins=[lo], sizes=[hi - lo], colors=[(160, 160, 160)]),
                static=True,
            )

    def log_iteration(
        self, iteration: int, positions: np.ndarray, costs: np.ndarray, best_cost: float,
        *, population: bool = True,
    ) -> None:
        """Log one optimiser iteration on the ``iteration`` sequence timeline.

        Parameters
        ----------
        iteration : int
            Iteration index (0-based or 1-based, as the optimiser counts).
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
        positions = np.asarray(positions, dtype=float)
        costs = np.asarray(costs, dtype=float).reshape(-1)
        if positions.ndim != 2 or positions.shape[1] != len(self.gain_names):
            raise ValueError(
                f"positions must have shape (n, {len(self.gain_names)}), got {positions.shape}"
            )
        if len(costs) != len(positions):
            raise ValueError(f"{len(costs)} costs for {len(positions)} positions")

        self._rec.set_time(ITERATION_TIMELINE, sequence=int(iteration))
        self._log_costs(costs, float(best_cost))
        self._update_best(positions, costs)
        if population:
            self._log_population(positions, costs)

    def _log_costs(self, costs: np.ndarray, best_cost: float) -> None:
        self._rec.log(BEST_COST_ENTITY, rr.Scalars(best_cost if np.isfinite(best_cost) else np.nan))
        finite = costs[np.isfinite(costs)]
        if finite.size:
            self._rec.log(f"{ITERATION_COST_ENTITY}/min", rr.Scalars(float(finite.min())))
            self._rec.log(f"{ITERATION_COST_ENTITY}/median", rr.Scalars(float(np.median(finite))))

    def _update_best(self, positions: np.ndarray, costs: np.ndarray) -> None:
        finite = np.isfinite(costs)
        if finite.any():
            i = int(np.argmin(np.where(finite, costs, np.inf)))
            if costs[i] <= self._best_cost:
                self._best_cost = float(costs[i])
                self._best_position = positions[i].copy()
        if self._best_position is None:
            return
        for name, value in zip(self.gain_names, self._best_position, strict=True):
            self._rec.log(f"{BEST_GAINS_ENTITY}/{name}", rr.Scalars(float(value)))

    def _log_population(self, positions: np.ndarray, costs: np.ndarray) -> None:
        pts = positions
        if self.bounds is not None:
            # Non-finite or out-of-box positions would blow up the view's auto-range.
            pts = np.clip(np.nan_to_num(pts, nan=np.nan), self.bounds[:, 0], self.bounds[:, 1])
        keep = np.isfinite(pts).all(axis=1)
        colors = cost_colors(costs)[keep]
        labels = [f"SSE={c:.6g}" for c in costs[keep]]
        for pair in self._pairs:
            self._rec.log(
                _plane_entity(self.gain_names, pair),
                rr.Points2D(pts[keep][:, list(pair)], colors=colors, labels=labels, show_labels=False),
            )

    def log_trajectory(self, columns: Mapping[str, np.ndarray]) -> None:
        """Log the closed-loop trajectory as whole series on the ``sim_time`` timeline.

        Parameters
        ----------
        columns : Mapping[str, numpy.ndarray]
            Must contain ``"t"`` (simulation time, s). Any of ``r`` (cm), ``x1`` (cm),
            ``e`` (cm), ``x2`` (cm/s), ``x3`` (N/cm^2), ``u`` (V), ``S`` are logged to their
            entities (see :data:`TRAJECTORY_ENTITIES`); other keys are ignored.
        """
        if "t" not in columns:
            raise KeyError("trajectory columns must include 't' (simulation time, s)")
        t = np.asarray(columns["t"], dtype=float)
        # Duration in integer nanoseconds so that 1 ms samples are exact on read-back.
        times = rr.TimeColumn(SIM_TIMELINE, duration=np.rint(t * 1e9).astype("timedelta64[ns]"))
        for key, (entity, label, rgb) in TRAJECTORY_ENTITIES.items():
            if key not in columns:
                continue
            values = np.asarray(columns[key], dtype=float)
            if values.shape != t.shape:
                raise ValueError(f"column {key!r} has shape {values.shape}, t has {t.shape}")
            self._rec.log(entity, rr.SeriesLines(names=label, colors=[rgb]), static=True)
            self._rec.send_columns(entity, indexes=[times], columns=rr.Scalars.columns(scalars=values))

    # -- finishing -------------------------------------------------------------------------
    def _shutdown_stream(self) -> None:
        self._rec.flush()
        # Closes the file sink (writing the footer) before the file is renamed or removed.
        self._rec.disconnect()

    def close(self) -> None:
        """Flush the stream and atomically move the recording onto ``path``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._shutdown_stream()
        except BaseException as exc:
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._stack.close()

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
        with contextlib.suppress(Exception):
            self._shutdown_stream()
        # atomic_path removes the temporary file when it sees the exception.
        self._stack.__exit__(exc_type, exc, tb)


# -- reading -------------------------------------------------------------------------------
_DROP_COLUMNS = {"rerun.controls.RowId", "log_time", "log_tick"}


def _to_numpy_cell(cell: object) -> object:
    """Turn one component cell (a list, possibly of fixed-size lists) into a numpy array."""
    if not isinstance(cell, (list, tuple, np.ndarray)):
        return None
    arr = np.asarray(list(cell))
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


def read_recording(path: str | Path) -> dict[str, pd.DataFrame]:
    """Read a recording back with Rerun's own reader (``rerun.chunk.RrdReader``).

    Parameters
    ----------
    path : str or os.PathLike
        An ``.rrd`` file written by :class:`JobRecorder`.

    Returns
    -------
    dict[str, pandas.DataFrame]
        Entity path (without the leading ``/``, e.g. ``"trajectory/position/x1"``) ->
        its logged rows, sorted by time. Index columns are ``iteration`` (int) and/or
        ``sim_time`` (``timedelta64[ns]``); component columns keep Rerun's names
        (``"Scalars:scalars"`` as floats, ``"Points2D:positions"`` as ``(n, 2)`` arrays, ...).
        An entity with time-indexed data lists only those rows (its static styling, such as
        series names and colours, is left out); a static-only entity (e.g. the search-box
        ``.../bounds``) lists its static rows. Rerun's internal ``__properties`` entities and
        the row-id column are left out.
    """
    reader = RrdReader(path)
    temporal: dict[str, list[pd.DataFrame]] = {}
    static: dict[str, list[pd.DataFrame]] = {}
    for chunk in reader.stream():
        entity = chunk.entity_path.lstrip("/")
        if entity.startswith("__") or chunk.is_empty:
            continue
        target = static if chunk.is_static else temporal
        target.setdefault(entity, []).append(_chunk_frame(chunk.to_record_batch()))
    for entity, parts in static.items():
        temporal.setdefault(entity, parts)
    return {entity: _tidy_entity(parts) for entity, parts in sorted(temporal.items())}
