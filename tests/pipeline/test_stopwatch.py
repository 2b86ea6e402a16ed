"""The stopwatch charges each section its own time, inner sections excluded."""

from __future__ import annotations

import time

import pytest

from pipeline.stopwatch import Stopwatch


def test_inner_sections_stop_the_outer_clock():
    clock = Stopwatch()
    with clock.section("optimiser"):
        time.sleep(0.02)
        for _ in range(2):
            with clock.section("simulation"):
                time.sleep(0.03)
    with clock.section("simulation"):
        time.sleep(0.01)
    assert clock.seconds["simulation"] == pytest.approx(0.07, abs=0.015)
    assert clock.seconds["optimiser"] == pytest.approx(0.02, abs=0.015)
    out = clock.breakdown(wall_time=0.2)
    assert set(out) == {"optimiser", "simulation", "other"}
    assert sum(out.values()) == pytest.approx(0.2, abs=1e-3)
