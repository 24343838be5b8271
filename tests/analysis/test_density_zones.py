"""Density grid (sums, coverage, nodata) and management zones (a partition of the surveyed
area, every tree in exactly one zone)."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldcount.analysis.density import density_grid
from fieldcount.analysis.zones import cell_rules, management_zones
from fieldcount.config import ZoneConfig, ZoneRule
from fieldcount.errors import ConfigError

X0, Y0 = 305_000.0, 6_185_000.0


def field(n=200, seed=0):
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(X0 + 3, X0 + 97, n), rng.uniform(Y0 + 3, Y0 + 57, n)])
    cls = rng.choice(["small", "young", "large"], n, p=[0.2, 0.3, 0.5])
    area = shapely.Polygon([(X0, Y0), (X0 + 100, Y0 - 2), (X0 + 104, Y0 + 60), (X0 - 3, Y0 + 61)])
    return xy, cls, area


def test_density_sums_to_the_count_and_coverage_matches_the_area():
    xy, cls, area = field()
    g = density_grid(xy, cls, area, 10.0)
    assert g.x0_m % 10 == 0 and g.y0_m % 10 == 0  # on the UTM grid
    assert np.nansum(g.trees_per_ha) * g.cell_ha == pytest.approx(len(xy))
    assert g.coverage.sum() * 100.0 == pytest.approx(area.area, rel=1e-6)
    for c in ("small", "young", "large"):
        assert g.class_count[c].sum() == (cls == c).sum()
    # outside the footprints: no data, not zero
    assert np.isnan(g.trees_per_ha[~g.covered]).all()
    assert (~g.covered).any()


@settings(max_examples=30, deadline=None)
@given(cell=st.floats(2.0, 40.0), seed=st.integers(0, 1000))
def test_density_sum_for_any_cell_size(cell, seed):
    xy, cls, area = field(80, seed)
    g = density_grid(xy, cls, area, cell)
    assert g.count.sum() == len(xy)
    assert np.nansum(g.trees_per_ha) * g.cell_ha == pytest.approx(len(xy))
    assert (g.coverage <= 1.0 + 1e-9).all()


def _rules(by="density"):
    if by == "density":
        return ZoneConfig(
            by="density",
            unit="kg/ha",
            rules=(
                ZoneRule(name="sparse", rate=50.0, max_per_ha=250.0),
                ZoneRule(name="normal", rate=80.0, min_per_ha=250.0, max_per_ha=450.0),
            ),
            default_rate=100.0,
        )
    return ZoneConfig(
        by="size_class",
        rules=tuple(
            ZoneRule(name=c, rate=r, size_class=c)
            for c, r in (("small", 1.0), ("young", 2.0), ("large", 3.0), ("none", 0.0))
        ),
    )


@pytest.mark.parametrize("by", ["density", "size_class"])
def test_zones_partition_the_area_and_hold_every_tree_once(by):
    xy, cls, area = field(seed=4)
    g = density_grid(xy, cls, area, 10.0)
    zones = management_zones(g, _rules(by), area, xy)
    assert len(zones) >= 2
    assert sum(z.area_m2 for z in zones) == pytest.approx(area.area, rel=1e-4)
    inside = np.array([[z.geometry.contains(shapely.Point(p)) for z in zones] for p in xy])
    assert (inside.sum(axis=1) == 1).all()
    assert sum(z.trees for z in zones) == len(xy)
    for z in zones:  # no two zones overlap
        for o in zones:
            if o is not z:
                assert z.geometry.intersection(o.geometry).area < 1e-6


def test_zone_rules_pick_the_first_match_and_the_default():
    xy, cls, area = field(seed=1)
    g = density_grid(xy, cls, area, 10.0)
    which = cell_rules(g, _rules())
    assert (which[~g.covered] == -2).all()
    dens = g.count / (np.maximum(g.coverage, 0.25) * g.cell_ha)
    assert (dens[which == 0] < 250).all()
    assert ((dens[which == 1] >= 250) & (dens[which == 1] < 450)).all()
    assert (dens[which == -1] >= 450).all()


def test_no_rules_no_zones_and_bad_rules_refused():
    xy, cls, area = field()
    assert management_zones(density_grid(xy, cls, area), ZoneConfig(), area, xy) == []
    with pytest.raises(ConfigError):
        ZoneRule(name="x", rate=1.0, min_per_ha=300.0, max_per_ha=100.0)
    with pytest.raises(ConfigError):
        ZoneConfig(by="size_class", rules=(ZoneRule(name="x", rate=1.0),))
    with pytest.raises(ConfigError):
        ZoneConfig(rules=(ZoneRule(name="a", rate=1.0), ZoneRule(name="a", rate=2.0)))


def test_zones_by_crown_height():
    xy, cls, area = field(seed=3)
    # a block of tall trees in the east, short ones in the west, some without a height
    h = np.where(xy[:, 0] > X0 + 50, 4.0, 1.5)
    h[::7] = np.nan
    g = density_grid(xy, cls, area, 10.0, h)
    cfg = ZoneConfig(
        by="height",
        rules=(
            ZoneRule(name="short", rate=1.0, max_height_m=2.5),
            ZoneRule(name="tall", rate=2.0, min_height_m=2.5),
        ),
    )
    which = cell_rules(g, cfg)
    has = np.isfinite(g.height_m)
    assert (which[has & (g.height_m < 2.5)] == 0).all() and (which[g.height_m >= 2.5] == 1).all()
    assert (which[g.covered & ~has] == -1).all()  # no height: the default rate
    zones = management_zones(g, cfg, area, xy)
    assert sum(z.trees for z in zones) == len(xy)
    with pytest.raises(ConfigError):
        ZoneConfig(by="height", rules=(ZoneRule(name="x", rate=1.0, max_per_ha=10.0),))
    with pytest.raises(ConfigError):
        ZoneConfig(rules=(ZoneRule(name="x", rate=1.0, min_height_m=2.0),))
    with pytest.raises(ConfigError):
        ZoneRule(name="x", rate=1.0, min_height_m=3.0, max_height_m=2.0)
