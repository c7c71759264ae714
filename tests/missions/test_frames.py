"""Mission ENU <-> MAVLink NED, both ways."""

from hypothesis import given
from hypothesis import strategies as st

from missions.frames import enu_to_ned, ned_to_enu

coord = st.floats(-1e5, 1e5, allow_nan=False)


def test_known_values() -> None:
    assert enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    assert ned_to_enu((2.0, 1.0, -3.0)) == (1.0, 2.0, 3.0)


@given(coord, coord, coord)
def test_round_trips(x: float, y: float, z: float) -> None:
    assert ned_to_enu(enu_to_ned((x, y, z))) == (x, y, z)
    assert enu_to_ned(ned_to_enu((x, y, z))) == (x, y, z)
