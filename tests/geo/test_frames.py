import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.errors import GeometryError
from fieldcount.geo import LocalFrame, utm_crs_for

lat_st = st.floats(-85.0, 85.0)
lon_st = st.floats(-180.0, 180.0)


@given(
    lat0=lat_st,
    lon0=lon_st,
    e=st.floats(-3000, 3000),
    n=st.floats(-3000, 3000),
    u=st.floats(-200, 500),
)
@settings(max_examples=60, deadline=None)
def test_enu_round_trip_everywhere(lat0, lon0, e, n, u):
    fr = LocalFrame(lat0, lon0, 100.0)
    lat, lon, alt = fr.to_geodetic(np.array([e, n, u]))
    back = fr.to_enu(lat, lon, alt)
    np.testing.assert_allclose(back, [e, n, u], atol=1e-6)


def test_axes_point_east_north_up():
    fr = LocalFrame(45.0, 10.0, 0.0)
    east = fr.to_enu(45.0, 10.001, 0.0)
    north = fr.to_enu(45.001, 10.0, 0.0)
    assert east[0] > 78 and abs(east[1]) < 0.01
    assert north[1] > 111 and abs(north[0]) < 1e-6
    assert abs(fr.to_enu(45.0, 10.0, 5.0)[2] - 5.0) < 1e-9


def test_antimeridian_is_continuous():
    fr = LocalFrame(-17.0, 179.9995, 0.0)
    west = fr.to_enu(-17.0, 179.999, 0.0)
    east = fr.to_enu(-17.0, -179.999, 0.0)  # across the antimeridian
    assert west[0] < 0 < east[0]
    assert abs(east[0] - west[0] - 0.002 * 111320 * np.cos(np.radians(17))) < 1.0
    lat, lon, _ = fr.to_geodetic(east)
    assert abs(lon - (-179.999)) < 1e-9


def test_bad_origin():
    with pytest.raises(GeometryError):
        LocalFrame(95.0, 0.0)


@pytest.mark.parametrize(
    ("lat", "lon", "epsg"),
    [
        (45.0, 10.0, 32632),
        (-34.45, 150.88, 32756),
        (38.6, -121.9, 32610),
        (-0.93, 37.08, 32737),
        (60.0, 5.0, 32632),
        (78.0, 15.0, 32633),
        (10.0, 179.99, 32660),
        (10.0, -179.99, 32601),
    ],
)
def test_utm_zone(lat, lon, epsg):
    assert utm_crs_for(lat, lon).to_epsg() == epsg
