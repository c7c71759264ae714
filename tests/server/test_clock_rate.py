"""A vehicle's clock rate over the recent past, and the failsafe timeout that follows it."""

from __future__ import annotations

import asyncio
import copy
from typing import Any, cast

import pytest

from server.execution.failsafe import FailsafeGuard, Saved, Written, timeout_for, timeout_now
from server.mavlink.params import ParamClient, ParamValue
from server.mavlink.vehicles import CLOCK_SAMPLES, CLOCK_WINDOW_S, VehicleRegistry, VehicleState


def _state() -> VehicleState:
    return VehicleState(system_id=1, address=("127.0.0.1", 1))


def _feed(state: VehicleState, wall0: float, clock0: float, rate: float, wall_s: float) -> None:
    """Positions at 20 Hz of wall time for ``wall_s`` from ``wall0``, the clock at ``rate``."""
    for k in range(int(wall_s * 20) + 1):
        state.note_clock(wall0 + k / 20, clock0 + rate * k / 20)


def test_recent_rate_follows_a_speed_up_change_the_anchor_averages_away() -> None:
    state = _state()
    _feed(state, 100.0, 0.0, 3.0, 10.0)
    assert state.recent_clock_rate() == pytest.approx(3.0)
    _feed(state, 110.0, 30.0, 12.0, CLOCK_WINDOW_S + 0.5)
    assert state.recent_clock_rate() == pytest.approx(12.0)
    since_anchor = state.clock_rate()
    assert since_anchor is not None and since_anchor < 6.0
    assert len(state.clock_samples) <= CLOCK_SAMPLES


def test_recent_rate_midway_through_a_change_lies_between() -> None:
    state = _state()
    _feed(state, 0.0, 0.0, 3.0, 10.0)
    _feed(state, 10.0, 30.0, 12.0, CLOCK_WINDOW_S / 2)
    rate = state.recent_clock_rate()
    assert rate is not None and 5.0 < rate < 10.0


def test_a_clock_that_restarts_is_anchored_anew() -> None:
    state = _state()
    _feed(state, 0.0, 500.0, 10.0, 5.0)
    _feed(state, 5.05, 0.0, 2.0, 0.2)
    assert state.recent_clock_rate() is None, "too little since the restart"
    assert state.clock_rate() is None
    _feed(state, 5.3, 0.5, 2.0, 2.0)
    assert state.recent_clock_rate() == pytest.approx(2.0)
    assert state.clock_rate() == pytest.approx(2.0, rel=0.02)


def test_too_few_samples_give_no_rate() -> None:
    state = _state()
    assert state.recent_clock_rate() is None
    state.note_clock(1.0, 10.0)
    assert state.recent_clock_rate() is None
    _feed(state, 1.05, 10.5, 10.0, 0.3)
    assert state.recent_clock_rate() is None, "under half a second of wall time"
    _feed(state, 1.4, 14.0, 10.0, 0.3)
    assert state.recent_clock_rate() == pytest.approx(10.0)


def test_a_stalled_feed_gives_the_rate_of_its_last_window_only() -> None:
    """Samples older than the window are ignored, even when they are all there is."""
    state = _state()
    _feed(state, 0.0, 0.0, 5.0, 2.0)
    state.note_clock(30.0, 20.0)
    assert state.recent_clock_rate() is None


def test_timeout_for_scales_and_clamps() -> None:
    assert timeout_for(3.0, 10.0) == 30.0
    assert timeout_for(3.0, None) == 3.0
    assert timeout_for(3.0, 0.4) == 3.0, "a slow clock never shortens the wall timeout"
    assert timeout_for(1.0, 1.0) == 2.0 and timeout_for(3.0, 100.0) == 120.0


def test_timeout_now_rewrites_only_past_the_margin() -> None:
    assert timeout_now(3.0, 11.8, written=9.0) == pytest.approx(35.4)
    assert timeout_now(3.0, 3.2, written=9.0) is None, "within the margin"
    assert timeout_now(3.0, 2.0, written=9.0) is None, "longer than needed, not halved"
    assert timeout_now(3.0, 1.0, written=9.0) == 3.0, "under half: shortened"
    assert timeout_now(3.0, 300.0, written=120.0) is None, "already the longest"


class _Params:
    """Records PARAM_SETs: the link is beside the point here (tests/server/test_failsafe.py
    flies the real one)."""

    def __init__(self) -> None:
        self.sets: list[tuple[int, str, float]] = []

    async def set(self, sysid: int, name: str, value: float, param_type: int) -> ParamValue:
        self.sets.append((sysid, name, value))
        return ParamValue(value, param_type)


def _guard(rate: float) -> tuple[FailsafeGuard, _Params, VehicleState]:
    registry = VehicleRegistry()
    state = registry.vehicles[1] = _state()
    _feed(state, 0.0, 0.0, rate, CLOCK_WINDOW_S)
    params = _Params()
    guard = FailsafeGuard(cast(ParamClient, params), registry, 250, "rtl", 3.0, heartbeat_s=0.25)
    guard.written[1] = Written(9.0, 3.0)
    return guard, params, state


SAVED: Saved = {"FS_GCS_TIMEOUT": {"value": 5.0, "type": 9.0}}


def _follow(guard: FailsafeGuard, saved: Saved) -> list[tuple[str, Any]]:
    return asyncio.run(guard.follow(1, saved))


def test_follow_rewrites_the_timeout_and_keeps_the_saved_values() -> None:
    guard, params, _ = _guard(12.0)
    saved = copy.deepcopy(SAVED)
    events = _follow(guard, saved)
    assert events == [("failsafe_updated", "FS_GCS_TIMEOUT 9 -> 36 s (clock 3.0x -> 12.0x)")]
    assert params.sets == [(1, "FS_GCS_TIMEOUT", 36.0)]
    assert guard.written[1] == Written(36.0, pytest.approx(12.0))
    assert saved == SAVED, "the vehicle's own values stay the ones to restore"
    assert _follow(guard, saved) == [] and len(params.sets) == 1, "nothing new: nothing written"


def test_follow_warns_once_when_even_the_longest_timeout_is_too_short() -> None:
    guard, params, _ = _guard(200.0)
    events = _follow(guard, copy.deepcopy(SAVED))
    assert [k for k, _ in events] == ["failsafe_updated", "failsafe_short"], events
    assert "0.60 s of wall time" in events[1][1]
    assert params.sets[-1] == (1, "FS_GCS_TIMEOUT", 120.0)
    assert _follow(guard, copy.deepcopy(SAVED)) == [], "warned once"


def test_follow_leaves_a_vehicle_not_armed_or_without_a_rate_alone() -> None:
    guard, params, state = _guard(12.0)
    guard.written.clear()
    assert _follow(guard, SAVED) == []
    guard.written[1] = Written(9.0, 3.0)
    state.clock_samples.clear()
    assert _follow(guard, SAVED) == [] and params.sets == []
