"""Flights of one field merged; the change between two surveys."""

import numpy as np
import shapely

from fieldcount.survey.fields import merge_flights, survey_change


def lattice(n=10, m=8, a=4.0, b=6.0):
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    return np.column_stack([i.ravel() * a, j.ravel() * b]).astype(float)


def test_overlapping_flights_merge_and_a_flight_never_merges_its_own_trees():
    xy = lattice()
    rng = np.random.default_rng(0)
    west, east = xy[xy[:, 0] <= 20], xy[xy[:, 0] >= 16]  # two flights sharing two columns
    pts = np.vstack(
        [west + rng.normal(0, 0.15, west.shape), east + rng.normal(0, 0.15, east.shape)]
    )
    flight = np.r_[np.zeros(len(west), int), np.ones(len(east), int)]
    labels, pos, radius = merge_flights(pts, flight, np.ones(len(pts)))
    assert len(pos) == len(xy) and 0.3 <= radius <= 2.0
    # two very close trees of one flight stay two
    close = np.array([[0.0, 0.0], [0.4, 0.0], [0.3, 0.1]])
    lab, pos2, _ = merge_flights(close, np.array([0, 0, 1]), np.ones(3), radius_m=1.0)
    assert len(pos2) == 2 and lab[0] != lab[1]


def test_survey_change_new_gone_grown():
    xy = lattice()
    d0 = np.full(len(xy), 2.0)
    before = xy.copy()
    after = xy[5:].copy() + 0.1  # five trees gone
    d1 = d0[5:].copy()
    d1[:3] = 2.6  # three grew
    after = np.vstack([after, [[100.0, 100.0], [2.0, 3.0]]])  # one outside, one new
    d1 = np.r_[d1, 1.0, 0.8]
    seen = shapely.box(-5, -5, 60, 60)
    ch = survey_change(before, d0, after, d1, seen)
    c = ch.counts()
    assert c["gone"] == 5 and c["new"] == 1 and c["grown"] == 3 and c["shrunk"] == 0
    assert c["same"] == len(xy) - 5 - 3
    assert np.isnan(ch.diameter_before_m[ch.status == "new"]).all()
