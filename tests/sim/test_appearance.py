"""The simulator's drawn look: per flight, from ranges, recorded; overcast has no lit side;
ground cover is green where asked; the default look leaves earlier scenarios as they were."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fieldcount.sim import load_scenario
from fieldcount.sim.ground import render_ground
from fieldcount.sim.orchard import make_orchard
from fieldcount.sim.scenario import AppearanceConfig, draw_look


def test_look_drawn_within_ranges_and_by_seed():
    cfg = AppearanceConfig(
        overcast_probability=0.5,
        crown_texture=(0.0, 0.3),
        ground_cover=(0.2, 0.9),
        exposure=(0.7, 1.2),
        white_balance=0.05,
        bitrate_mbps=(5.0, 40.0),
    )
    looks = [draw_look(cfg, np.random.default_rng(s)) for s in range(40)]
    assert {lk.overcast for lk in looks} == {True, False}
    assert all(0.0 <= lk.crown_texture <= 0.3 and 0.2 <= lk.ground_cover <= 0.9 for lk in looks)
    assert all(5.0 <= lk.bitrate_mbps <= 40.0 for lk in looks)
    assert draw_look(cfg, np.random.default_rng(3)) == draw_look(cfg, np.random.default_rng(3))


def test_shipped_scenarios_have_their_looks():
    assert load_scenario("calm").appearance == AppearanceConfig()  # the first renderer's look
    for name in ("grass", "overcast", "high"):
        assert load_scenario(name).appearance != AppearanceConfig()
    assert load_scenario("overcast").appearance.overcast_probability == 1.0
    assert load_scenario("high").flight.altitude_m == 100.0


def _field(look_changes: dict):
    sc = load_scenario("calm").replace(orchard={"rows": 2, "trees_per_row": 3, "weeds_per_ha": 0.0})
    rng = np.random.default_rng(0)
    o = make_orchard(sc.orchard, rng)
    lo, hi = o.xy_enu.min(axis=0) - 4, o.xy_enu.max(axis=0) + 4
    look = draw_look(AppearanceConfig(**look_changes), np.random.default_rng(1))
    tex = render_ground(o, sc.orchard, sc.sun, (lo[0], hi[0], lo[1], hi[1]), 0.03, rng, look)
    return o, tex


def _lit_offset(o, tex) -> float:
    """Mean brightness-centroid offset of the crowns, in crown radii (0: no lit side)."""
    img = tex.levels[0].astype(float).mean(axis=2)
    offs = []
    for k in range(o.n_trees):
        c = tex.to_px(o.xy_enu[k])
        r = o.diameter_m[k] / 2 / tex.res_m * 0.8
        ys, xs = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
        m = (xs - c[0]) ** 2 + (ys - c[1]) ** 2 < r * r
        w = img[m]
        offs.append(
            math.hypot((w * xs[m]).sum() / w.sum() - c[0], (w * ys[m]).sum() / w.sum() - c[1]) / r
        )
    return float(np.mean(offs))


def test_overcast_has_no_lit_side():
    o, sunny = _field({})
    _, dull = _field({"overcast_probability": 1.0})
    assert _lit_offset(o, sunny) > 4 * _lit_offset(o, dull)


@pytest.mark.parametrize("cover", [0.3, 0.8])
def test_ground_cover_share(cover):
    o, tex = _field({"ground_cover": (cover, cover), "cover_greenness": (1.0, 1.0)})
    img = tex.levels[0].astype(float)
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    exg = (2 * g - r - b) / np.maximum(r + g + b, 1)
    ground = np.ones(exg.shape, bool)
    for k in range(o.n_trees):  # the crowns are green too: leave them out
        c = tex.to_px(o.xy_enu[k])
        rr = o.diameter_m[k] / tex.res_m
        ys, xs = np.ogrid[0 : img.shape[0], 0 : img.shape[1]]
        ground &= (xs - c[0]) ** 2 + (ys - c[1]) ** 2 > rr * rr
    green = (exg[ground] > 0.1).mean()
    assert abs(green - cover) < 0.15
