"""The closed-form NED -> geodetic conversion agrees with pymap3d everywhere it is used."""

from __future__ import annotations

import pymap3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.frames import Home, ned_to_geodetic
from sitl.geodesy import ned_to_geodetic_fast

offset = st.floats(-20000.0, 20000.0)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-89.0, 89.0), st.floats(-180.0, 180.0), st.floats(-400.0, 9000.0),
    offset, offset, offset,
)  # fmt: skip
def test_agrees_with_pymap3d(lat0: float, lon0: float, alt0: float, n: float, e: float,
                             d: float) -> None:  # fmt: skip
    lat, lon, alt = ned_to_geodetic_fast(n, e, d, lat0, lon0, alt0)
    ref = pymap3d.ned2geodetic(n, e, d, lat0, lon0, alt0)
    assert lat == pytest.approx(float(ref[0]), abs=1e-10)  # about 10 um
    assert abs((lon - float(ref[1]) + 180.0) % 360.0 - 180.0) < 1e-10
    assert alt == pytest.approx(float(ref[2]), abs=1e-5)


def test_frames_uses_it() -> None:
    home = Home(47.397742, 8.545594, 488.0)
    assert ned_to_geodetic(120.0, -40.0, -15.0, home) == ned_to_geodetic_fast(
        120.0, -40.0, -15.0, home.lat_deg, home.lon_deg, home.alt_m
    )
