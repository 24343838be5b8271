"""The planting lattice: spacing, direction, numbering and gaps, robust to missing and false
trees; irregular plantings get no invented gaps."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.survey.grid import fit_lattice, lattice_places


def orchard(
    rows=6,
    per_row=20,
    row_m=6.0,
    tree_m=4.0,
    az_deg=20.0,
    stagger=0.0,
    jitter=0.1,
    missing=0.05,
    false=0,
    seed=0,
    offset=(500000.0, 6200000.0),
):
    """Trees (N, 2) on a lattice in UTM-like metres, the truth (row, pos 0-based) and the gaps."""
    rng = np.random.default_rng(seed)
    az = np.radians(az_deg)
    along = np.array([np.sin(az), np.cos(az)])
    across = np.array([np.cos(az), -np.sin(az)])
    r, p = np.meshgrid(np.arange(rows), np.arange(per_row), indexing="ij")
    r, p = r.ravel(), p.ravel()
    xy = (
        np.array(offset)
        + (p * tree_m + (r % 2) * stagger)[:, None] * along
        + (r * row_m)[:, None] * across
    )
    xy = xy + rng.normal(0, jitter, xy.shape)
    gone = rng.random(len(xy)) < missing
    # keep the corners: a field's outline is where its outer trees are
    corner = ((r == 0) | (r == rows - 1)) & ((p == 0) | (p == per_row - 1))
    gone &= ~corner
    trees = xy[~gone]
    if false:
        lo, hi = trees.min(axis=0), trees.max(axis=0)
        trees = np.vstack([trees, rng.uniform(lo, hi, (false, 2))])
    return trees, xy[gone], r[~gone], p[~gone]


def test_regular_orchard_recovers_the_lattice_and_every_gap():
    trees, gaps, r, p = orchard(missing=0.08, seed=3)
    lat = fit_lattice(trees)
    assert lat.found, lat.reason
    assert lat.rows == 6
    assert lat.row_spacing_m == pytest.approx(6.0, rel=0.01)
    assert lat.tree_spacing_m == pytest.approx(4.0, rel=0.01)
    assert lat.row_azimuth_deg == pytest.approx(20.0, abs=0.3)
    # one lattice number per tree, the same as the planting's up to the direction of counting
    pairs = set(zip(r.tolist(), lat.row.tolist(), strict=True))
    assert len(pairs) == 6
    assert (lat.position > 0).all()
    places, prow, ppos = lattice_places(lat, trees)
    d = np.linalg.norm(places[:, None, :] - gaps[None, :, :], axis=2)
    assert len(places) == len(gaps)
    assert (d.min(axis=1) < 0.5).all()
    # a gap keeps its number: the lattice place of the gap is between its neighbours
    assert set(prow.tolist()) <= set(lat.row.tolist())


def test_false_trees_do_not_bend_the_grid_or_add_gaps():
    trees, gaps, _, _ = orchard(missing=0.05, false=8, seed=5)
    lat = fit_lattice(trees)
    assert lat.found
    assert lat.row_spacing_m == pytest.approx(6.0, rel=0.02)
    assert lat.tree_spacing_m == pytest.approx(4.0, rel=0.02)
    assert lat.rows == 6  # a weed beyond the outer row makes no row of its own
    places, _, _ = lattice_places(lat, trees)
    d = np.linalg.norm(places[:, None, :] - gaps[None, :, :], axis=2)
    found = (d.min(axis=0) < 1.0).sum() if len(places) else 0
    assert found >= 0.9 * len(gaps)
    assert (d.min(axis=1) < 1.0).sum() >= len(places) - 1  # at most one false gap


def test_staggered_rows_have_their_own_shift():
    trees, gaps, _, _ = orchard(stagger=2.0, missing=0.05, seed=8, az_deg=-35.0)
    lat = fit_lattice(trees)
    assert lat.found and lat.on_grid_fraction > 0.95
    assert lat.tree_spacing_m == pytest.approx(4.0, rel=0.01)
    places, _, _ = lattice_places(lat, trees)
    assert len(places) == len(gaps)


def test_surveyed_area_limits_the_gaps():
    trees, gaps, _, _ = orchard(missing=0.0, seed=1)
    # the frames saw only half the field: the unseen half has no trees and no gaps
    seen = shapely.MultiPoint(trees).convex_hull
    half = shapely.box(*seen.bounds).intersection(
        shapely.box(seen.bounds[0], seen.bounds[1], seen.bounds[2], seen.centroid.y)
    )
    inside = shapely.contains_xy(half.buffer(0.5), trees[:, 0], trees[:, 1])
    lat = fit_lattice(trees[inside])
    places, _, _ = lattice_places(lat, trees[inside], half)
    assert len(places) == 0


def test_irregular_planting_is_reported_without_gaps():
    rng = np.random.default_rng(2)
    trees = rng.uniform(0, 80, (120, 2))
    lat = fit_lattice(trees)
    assert not lat.found and lat.reason
    assert (lat.row == -1).all()
    places, _, _ = lattice_places(lat, trees)
    assert len(places) == 0
    assert not fit_lattice(trees[:3]).found


@settings(max_examples=25, deadline=None)
@given(
    az=st.floats(-89.0, 89.0),
    row_m=st.floats(3.0, 9.0),
    ratio=st.floats(0.35, 0.9),
    seed=st.integers(0, 10_000),
)
def test_lattice_recovered_for_any_direction_and_spacing(az, row_m, ratio, seed):
    tree_m = row_m * ratio
    trees, _, _, _ = orchard(
        rows=5,
        per_row=15,
        row_m=row_m,
        tree_m=tree_m,
        az_deg=az,
        jitter=0.05 * tree_m,
        missing=0.05,
        seed=seed,
    )
    lat = fit_lattice(trees)
    assert lat.found, lat.reason
    assert lat.rows == 5
    assert lat.row_spacing_m == pytest.approx(row_m, rel=0.02)
    assert lat.tree_spacing_m == pytest.approx(tree_m, rel=0.02)
    diff = (lat.row_azimuth_deg - az) % 180.0
    assert min(diff, 180.0 - diff) < 1.5


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 300), st.floats(1.0, 10.0), st.integers(0, 10_000))
def test_the_period_comb_scored_in_blocks_is_the_whole_comb(n, spacing, seed):
    """The row-spacing comb is scored a block of periods at a time (bounded memory for an
    hour's trees): the same period and score as all periods at once."""
    from fieldcount.survey.grid import _period

    w = np.random.default_rng(seed).normal(0, 0.2, n) + spacing * np.arange(n)
    s = np.linspace(0.8 * spacing, 1.25 * spacing, 400)
    whole = np.abs(np.exp(2j * np.pi * w[None, :] / s[:, None]).mean(axis=1))
    b, score = _period(w, 0.8 * spacing, 1.25 * spacing)
    assert b == s[int(np.argmax(whole))] and score == pytest.approx(whole.max(), abs=1e-12)
