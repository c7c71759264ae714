"""The clock: pacing, as-fast-as-possible and falling behind, on a fake wall clock."""

from __future__ import annotations

import logging
import math

import pytest

from sitl.clock import SimClock


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_paced_at_speedup() -> None:
    wall = FakeWall()
    clock = SimClock(0.01, speedup=2.0, wall=wall)
    clock.advance(10)  # 0.1 s sim = 0.05 s wall at 2x
    assert clock.time_s == pytest.approx(0.1)
    assert clock.time_boot_ms == 100
    assert clock.wait_s() == pytest.approx(0.05)
    wall.t += 0.05
    assert clock.wait_s() == pytest.approx(0.0)
    assert clock.achieved_speedup() == pytest.approx(2.0)


@pytest.mark.parametrize("speedup", [0.0, math.inf])
def test_as_fast_as_possible(speedup: float) -> None:
    clock = SimClock(0.01, speedup=speedup, wall=FakeWall())
    clock.advance(1000)
    assert clock.as_fast_as_possible and clock.wait_s() == 0.0


def test_falling_behind_warns_once_and_rebases(caplog: pytest.LogCaptureFixture) -> None:
    wall = FakeWall()
    clock = SimClock(0.01, speedup=1.0, wall=wall)
    with caplog.at_level(logging.WARNING, logger="sitl.clock"):
        clock.advance(1)
        wall.t += 1.0  # one step took a whole second
        assert clock.wait_s() == 0.0
        clock.advance(1)
        assert clock.wait_s() == pytest.approx(0.01)  # paced again from here, no catch-up burst
        wall.t += 2.0
        clock.wait_s()
    assert sum("cannot keep up" in r.message for r in caplog.records) == 1


def test_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError):
        SimClock(0.0)
    with pytest.raises(ValueError):
        SimClock(0.01, speedup=-1.0)
