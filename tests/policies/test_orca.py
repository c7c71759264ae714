"""ORCA: separation kept in kinematic flights, speed limit, guidance when alone, obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from policies.base import FleetObservation
from policies.guidance import guidance_velocity
from policies.orca import ORCA_RADIUS_M, OrcaController, solve_velocity

DT = 0.1


def _obs(
    pos: np.ndarray,
    vel: np.ndarray,
    targets: np.ndarray,
    speed: float = 4.0,
    obstacles: np.ndarray | None = None,
    obstacle_vel: np.ndarray | None = None,
) -> FleetObservation:
    extra = {}
    if obstacles is not None:
        extra = {"obstacle_positions": obstacles, "obstacle_velocities": obstacle_vel}
    return FleetObservation(
        positions=pos,
        velocities=vel,
        targets=targets,
        max_speed_mps=np.full(len(pos), speed),
        **extra,
    )


def _fly(
    ctrl: OrcaController, start: np.ndarray, goals: np.ndarray, seconds: float, speed: float = 4.0
) -> tuple[np.ndarray, float]:
    """Kinematic flight (velocity = setpoint); returns final positions and minimum separation."""
    pos, vel = start.astype(float).copy(), np.zeros_like(start, dtype=float)
    min_sep = math.inf
    for _ in range(int(seconds / DT)):
        vel = ctrl.setpoints(_obs(pos, vel, goals, speed))
        pos = pos + vel * DT
        gap = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2)
        gap[np.diag_indices(len(pos))] = np.inf
        min_sep = min(min_sep, float(gap.min()))
    return pos, min_sep


def _circle(n: int, radius: float, z: float = 3.0) -> np.ndarray:
    ang = 2.0 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, z)], axis=1)


def test_head_on_pair_stays_apart_and_both_arrive() -> None:
    ctrl = OrcaController()
    start = np.array([[-10.0, 0.0, 3.0], [10.0, 0.0, 3.0]])
    goals = start[::-1].copy()
    final, min_sep = _fly(ctrl, start, goals, 30.0)
    assert min_sep > 2.0 * ctrl.radius_m
    assert np.linalg.norm(final - goals, axis=1).max() < 0.2


@pytest.mark.parametrize(("n", "radius"), [(4, 6.0), (5, 8.0), (6, 6.0)])
def test_antipodal_swap_keeps_separation_and_arrives(n: int, radius: float) -> None:
    ctrl = OrcaController()
    start = _circle(n, radius)
    goals = -start
    goals[:, 2] = start[:, 2]
    final, min_sep = _fly(ctrl, start, goals, 40.0)
    assert min_sep > 2.0 * ctrl.radius_m - 1e-6
    assert np.linalg.norm(final - goals, axis=1).max() < 0.3


def test_guidance_alone_would_collide_in_the_same_swap() -> None:
    """The yardstick is meaningful: without avoidance the swap passes through the centre."""

    class Straight(OrcaController):
        def setpoints(self, obs: FleetObservation) -> np.ndarray:
            return guidance_velocity(obs)

    start = _circle(6, 8.0)
    goals = -start
    goals[:, 2] = start[:, 2]
    _, min_sep = _fly(Straight(), start, goals, 20.0)
    assert min_sep < 0.5


def test_preferred_velocity_is_shielded_only_where_a_neighbour_forbids_it() -> None:
    """As a shield, ORCA keeps another controller's set-point unless it heads into a neighbour."""
    ctrl = OrcaController()
    pos = np.array([[-3.0, 0.0, 3.0], [3.0, 0.0, 3.0], [40.0, 40.0, 3.0]])
    obs = _obs(pos, np.zeros((3, 3)), pos.copy())  # at their targets: guidance says hover
    preferred = np.array([[4.0, 0.0, 0.5], [-4.0, 0.0, -0.5], [0.0, 3.0, 1.0]])
    out = ctrl.setpoints(obs, preferred=preferred)
    assert np.allclose(out[2], preferred[2])  # nobody near: flown as asked
    assert np.allclose(out[:2, 2], preferred[:2, 2])  # vertical is left to the controller
    assert out[0, 0] < 3.0 and out[1, 0] > -3.0  # the head-on closing speed is cut
    assert np.allclose(ctrl.setpoints(obs), 0.0)  # without it: guidance, which hovers here
    assert np.array_equal(preferred[0], [4.0, 0.0, 0.5])  # the caller's array is not changed


def test_shielded_head_on_pair_never_closes_inside_the_orca_distance() -> None:
    """Set-points aimed straight at each other, shielded, keep the pair 2 radii apart."""
    ctrl = OrcaController()
    start = np.array([[-8.0, 0.0, 3.0], [8.0, 0.0, 3.0]])
    pos, vel = start.copy(), np.zeros_like(start)
    closest = math.inf
    for _ in range(int(12.0 / DT)):
        ram = np.sign(pos[::-1] - pos) * np.array([4.0, 0.0, 0.0])  # each flies at the other
        vel = ctrl.setpoints(_obs(pos, vel, pos[::-1].copy()), preferred=ram)
        pos = pos + vel * DT
        closest = min(closest, float(np.linalg.norm(pos[0] - pos[1])))
    assert closest > 2.0 * ORCA_RADIUS_M["quad"] - 0.05, closest


def test_speed_limit_respected() -> None:
    rng = np.random.default_rng(3)
    ctrl = OrcaController()
    for _ in range(20):
        n = int(rng.integers(2, 30))
        pos = rng.uniform(-6, 6, (n, 3))
        pos[:, 2] = rng.uniform(2.0, 3.0, n)
        vel = rng.uniform(-5, 5, (n, 3))
        limits = rng.uniform(1.0, 6.0, n)
        obs = FleetObservation(
            positions=pos,
            velocities=vel,
            targets=rng.uniform(-20, 20, (n, 3)),
            max_speed_mps=limits,
        )
        v = ctrl.setpoints(obs)
        assert v.shape == (n, 3) and np.isfinite(v).all()
        assert (np.linalg.norm(v[:, :2], axis=1) <= limits + 1e-9).all()


def test_lone_or_distant_vehicles_get_exactly_the_guidance_velocity() -> None:
    ctrl = OrcaController()
    rng = np.random.default_rng(0)
    lone = _obs(
        np.array([[0.0, 0.0, 2.0]]), np.array([[1.0, -2.0, 0.3]]), np.array([[7.0, 3.0, 4.0]])
    )
    assert np.array_equal(ctrl.setpoints(lone), guidance_velocity(lone))
    apart = _obs(
        np.array([[0.0, 0.0, 2.0], [200.0, 0.0, 2.0], [0.0, 0.3, 9.0]]),
        rng.uniform(-1, 1, (3, 3)),
        rng.uniform(-5, 5, (3, 3)),
    )
    assert np.array_equal(ctrl.setpoints(apart), guidance_velocity(apart))


def test_neighbour_in_range_changes_the_velocity() -> None:
    ctrl = OrcaController()
    obs = _obs(
        np.array([[-3.0, 0.0, 2.0], [3.0, 0.0, 2.0]]),
        np.array([[4.0, 0.0, 0.0], [-4.0, 0.0, 0.0]]),
        np.array([[10.0, 0.0, 2.0], [-10.0, 0.0, 2.0]]),
    )
    v = ctrl.setpoints(obs)
    assert not np.allclose(v[:, :2], guidance_velocity(obs)[:, :2])
    assert np.array_equal(v[:, 2], guidance_velocity(obs)[:, 2])


def test_neighbour_closing_vertically_counts_before_it_arrives() -> None:
    """A neighbour 1.5 m above is ignored while it holds altitude, avoided while it sinks."""
    ctrl = OrcaController(vertical_gap_m=0.6)
    pos = np.array([[-3.0, 0.0, 3.0], [3.0, 0.0, 4.5]])
    goals = np.array([[10.0, 0.0, 3.0], [-10.0, 0.0, 4.5]])
    level = _obs(pos, np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]]), goals)
    assert np.array_equal(ctrl.setpoints(level), guidance_velocity(level))
    sinking = _obs(pos, np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, -1.0]]), goals)
    assert not np.allclose(ctrl.setpoints(sinking)[:, :2], guidance_velocity(sinking)[:, :2])


def test_vehicle_with_unknown_state_is_no_neighbour() -> None:
    """A vehicle whose telemetry is not finite does not bend the others' velocities."""
    ctrl = OrcaController()
    pos = np.array([[-3.0, 0.0, 2.0], [0.0, 1.0, 2.0]])
    vel = np.array([[4.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    obs = _obs(pos, vel, np.array([[10.0, 0.0, 2.0], [0.0, 1.0, 2.0]]))
    v = ctrl.setpoints(obs)
    assert np.array_equal(v[0], guidance_velocity(obs)[0])


def _obstacle_run() -> float:
    """A vehicle hovering on its waypoint while a non-reacting vehicle flies straight at it."""
    ctrl = OrcaController()
    pos, home = np.array([[0.0, 0.0, 3.0]]), np.array([[0.0, 0.0, 3.0]])
    vel = np.zeros((1, 3))
    other, other_vel = np.array([[-12.0, 0.05, 3.0]]), np.array([[3.0, 0.0, 0.0]])
    min_sep = math.inf
    for _ in range(int(8.0 / DT)):
        vel = ctrl.setpoints(_obs(pos, vel, home, obstacles=other, obstacle_vel=other_vel))
        pos = pos + vel * DT
        other = other + other_vel * DT
        min_sep = min(min_sep, float(np.linalg.norm(pos - other)))
    return min_sep


def test_obstacle_is_avoided_by_the_vehicle_alone() -> None:
    assert _obstacle_run() > 2.0 * OrcaController().radius_m


def test_obstacles_carry_full_responsibility_vehicles_half() -> None:
    """A hovering vehicle dodges an oncoming obstacle twice as hard as an oncoming vehicle."""
    ctrl = OrcaController()
    pos, still = np.array([[0.0, 0.0, 3.0]]), np.zeros((1, 3))
    other, other_vel = np.array([[-6.0, 0.5, 3.0]]), np.array([[3.0, 0.0, 0.0]])
    v_obst = ctrl.setpoints(_obs(pos, still, pos.copy(), obstacles=other, obstacle_vel=other_vel))[
        0
    ]
    v_peer = ctrl.setpoints(
        _obs(np.vstack([pos, other]), np.vstack([still, other_vel]), np.vstack([pos, other]))
    )[0]
    assert np.linalg.norm(v_peer[:2]) > 0.1
    assert np.linalg.norm(v_obst[:2]) == pytest.approx(2.0 * np.linalg.norm(v_peer[:2]))


def test_linear_program_matches_a_grid_search() -> None:
    """The optimum is feasible and no feasible grid point lies closer to the preferred velocity."""
    rng = np.random.default_rng(7)
    grid = np.stack(np.meshgrid(np.linspace(-3, 3, 241), np.linspace(-3, 3, 241)), -1)
    grid = grid.reshape(-1, 2)
    checked = 0
    for _ in range(40):
        lines = []
        for _ in range(int(rng.integers(1, 6))):
            d = rng.normal(size=2)
            d /= np.linalg.norm(d)
            lines.append((*rng.uniform(-1.5, 1.5, 2), *d))
        pref = tuple(rng.uniform(-4, 4, 2))
        ok = np.linalg.norm(grid, axis=1) <= 3.0
        for px, py, dx, dy in lines:
            ok &= dx * (grid[:, 1] - py) - dy * (grid[:, 0] - px) >= 0.0
        if not ok.any():
            continue
        checked += 1
        vx, vy = solve_velocity(lines, 0, 3.0, pref)  # type: ignore[arg-type]
        assert math.hypot(vx, vy) <= 3.0 + 1e-9
        for px, py, dx, dy in lines:
            assert dx * (vy - py) - dy * (vx - px) >= -1e-9
        best = np.linalg.norm(grid[ok] - np.array(pref), axis=1).min()
        assert math.hypot(vx - pref[0], vy - pref[1]) <= best + 1e-9
    assert checked >= 20


def test_infeasible_program_falls_back_to_least_violation() -> None:
    """Two opposing half-planes with a gap: the fallback sits midway, violating both equally."""
    lines = [(0.0, 1.0, 1.0, 0.0), (0.0, -1.0, -1.0, 0.0)]  # y >= 1 and y <= -1
    vx, vy = solve_velocity(lines, 0, 3.0, (0.5, 2.0))  # type: ignore[arg-type]
    violations = [dx * (py - vy) - dy * (px - vx) for px, py, dx, dy in lines]
    assert violations[0] > 0 and abs(violations[0] - violations[1]) < 1e-9
    assert math.hypot(vx, vy) <= 3.0 + 1e-9


def test_airframe_radii_and_bad_arguments() -> None:
    assert OrcaController.for_airframe("nano").radius_m == ORCA_RADIUS_M["nano"]
    assert 2 * ORCA_RADIUS_M["quad"] > 1.5 and 2 * ORCA_RADIUS_M["nano"] > 0.3
    with pytest.raises(ValueError, match="airframe 'blimp'"):
        OrcaController.for_airframe("blimp")
    with pytest.raises(ValueError, match="time_horizon_s"):
        OrcaController(time_horizon_s=0.0)


def test_fifty_vehicles_get_bounded_finite_setpoints() -> None:
    """Fifty vehicles in one call: every set-point finite and within its speed limits.

    How long the call takes is measured by `swarmlink bench controller`, not here.
    """
    rng = np.random.default_rng(1)
    n = 50
    pos = np.column_stack([rng.uniform(-15, 15, (n, 2)), rng.uniform(2, 4, n)])
    obs = _obs(pos, rng.uniform(-3, 3, (n, 3)), rng.uniform(-15, 15, (n, 3)))
    ctrl = OrcaController()
    out = ctrl.setpoints(obs)
    assert out.shape == (n, 3)
    assert np.isfinite(out).all()
    assert (np.linalg.norm(out[:, :2], axis=1) <= obs.max_speed_mps + 1e-6).all()
    assert (np.abs(out[:, 2]) <= ctrl.max_vertical_mps + 1e-6).all()
