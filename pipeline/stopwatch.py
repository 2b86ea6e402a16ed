"""Where a job's time goes: wall-clock time summed per named section."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator


class Stopwatch:
    """Wall-clock seconds per section, exclusive: a section entered inside another one (the
    simulations the optimiser's loop calls) stops the outer one's clock until it ends.
    Sections may repeat; their times add up."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._running: list[str] = []
        self._since = 0.0

    def _charge(self, now: float) -> None:
        if self._running:
            name = self._running[-1]
            self.seconds[name] = self.seconds.get(name, 0.0) + now - self._since
        self._since = now

    @contextlib.contextmanager
    def section(self, name: str) -> Iterator[None]:
        """Add the time spent in the block, less its inner sections, to ``name``, s."""
        self._charge(time.perf_counter())
        self._running.append(name)
        try:
            yield
        finally:
            self._charge(time.perf_counter())
            self._running.pop()

    def breakdown(self, wall_time: float) -> dict[str, float]:
        """The sections and ``other`` (the rest of ``wall_time``, s), rounded to 0.1 ms."""
        out = {name: round(value, 4) for name, value in self.seconds.items()}
        out["other"] = round(max(wall_time - sum(self.seconds.values()), 0.0), 4)
        return out
