"""Frame conversions: known values and round trips both ways."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sitl.frames import (
    Home,
    enu_to_geodetic,
    enu_to_ned,
    euler_ned_frd_to_quat_enu_flu,
    flu_to_frd,
    geodetic_to_enu,
    geodetic_to_ned,
    heading_to_local_ned,
    ned_to_enu,
    ned_to_geodetic,
    quat_enu_flu_to_euler_ned_frd,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
    yaw_rate_ned_to_enu,
)

HOME = Home(47.397742, 8.545594, 488.0)
coord = st.floats(-5000.0, 5000.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def test_enu_ned_known_values() -> None:
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(2.0, 1.0, -3.0) == (1.0, 2.0, 3.0)
    assert flu_to_frd(0.1, 0.2, 0.3) == (0.1, -0.2, -0.3)


@given(coord, coord, coord)
def test_enu_ned_round_trip(x: float, y: float, z: float) -> None:
    assert ned_to_enu(*enu_to_ned(x, y, z)) == (x, y, z)
    assert enu_to_ned(*ned_to_enu(x, y, z)) == (x, y, z)


def test_yaw_known_values() -> None:
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)  # facing east
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)  # facing north
    assert yaw_ned_to_enu(math.pi) == pytest.approx(-math.pi / 2)  # facing south
    assert yaw_rate_ned_to_enu(0.5) == -0.5


@given(angle)
def test_yaw_round_trip(yaw: float) -> None:
    back = yaw_ned_to_enu(yaw_enu_to_ned(yaw))
    assert abs(wrap_pi(back - yaw)) < 1e-9


def test_geodetic_known_values() -> None:
    assert ned_to_geodetic(0.0, 0.0, 0.0, HOME) == pytest.approx((47.397742, 8.545594, 488.0))
    lat, lon, alt = ned_to_geodetic(111.2, 0.0, -10.0, HOME)
    assert lat - HOME.lat_deg == pytest.approx(1e-3, rel=0.01)  # ~111.2 km per degree
    assert lon == pytest.approx(HOME.lon_deg, abs=1e-9)
    assert alt == pytest.approx(498.0, abs=0.01)
    _, lon_e, _ = enu_to_geodetic(100.0, 0.0, 0.0, HOME)
    assert lon_e > HOME.lon_deg


@given(coord, coord, st.floats(-100.0, 500.0))
def test_geodetic_round_trip(n: float, e: float, d: float) -> None:
    back = geodetic_to_ned(*ned_to_geodetic(n, e, d, HOME), HOME)
    assert back == pytest.approx((n, e, d), abs=1e-4)
    enu = geodetic_to_enu(*enu_to_geodetic(e, n, -d, HOME), HOME)
    assert enu == pytest.approx((e, n, -d), abs=1e-4)


def test_attitude_known_values() -> None:
    # Body x pointing east in ENU: level, heading 90 deg in NED.
    assert quat_enu_flu_to_euler_ned_frd(0.0, 0.0, 0.0, 1.0) == pytest.approx(
        (0.0, 0.0, math.pi / 2)
    )
    # Nose up by 10 deg is a negative rotation about FLU y, a positive NED pitch.
    s, c = math.sin(math.radians(-5.0)), math.cos(math.radians(-5.0))
    roll, pitch, _ = quat_enu_flu_to_euler_ned_frd(0.0, s, 0.0, c)
    assert (roll, pitch) == pytest.approx((0.0, math.radians(10.0)))
    # Left side up (positive FLU roll) is right wing down: positive FRD roll.
    s, c = math.sin(math.radians(7.5)), math.cos(math.radians(7.5))
    roll, pitch, _ = quat_enu_flu_to_euler_ned_frd(s, 0.0, 0.0, c)
    assert (roll, pitch) == pytest.approx((math.radians(15.0), 0.0))


@given(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), angle)
def test_attitude_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = euler_ned_frd_to_quat_enu_flu(roll, pitch, yaw)
    r2, p2, y2 = quat_enu_flu_to_euler_ned_frd(*q)
    assert (r2, p2) == pytest.approx((roll, pitch), abs=1e-9)
    assert abs(wrap_pi(y2 - yaw)) < 1e-9


def test_heading_frame() -> None:
    # Facing east, "forward" is east and "right" is south.
    assert heading_to_local_ned(1.0, 0.0, 0.5, math.pi / 2) == pytest.approx((0.0, 1.0, 0.5))
    assert heading_to_local_ned(0.0, 1.0, 0.0, math.pi / 2) == pytest.approx((-1.0, 0.0, 0.0))


def test_closed_form_euler_from_rotation_matrix_agrees_with_the_quaternion_path() -> None:
    import numpy as np
    from scipy.spatial.transform import Rotation

    from sitl.frames import rot_enu_flu_to_euler_ned_frd
    from sitl.physics import _quat_to_rot

    rng = np.random.default_rng(3)
    for _ in range(50):
        q = Rotation.from_euler("xyz", rng.uniform([-1.2, -1.2, -3.1], [1.2, 1.2, 3.1])).as_quat()
        assert rot_enu_flu_to_euler_ned_frd(_quat_to_rot(*q)) == pytest.approx(
            quat_enu_flu_to_euler_ned_frd(*q), abs=1e-9)
