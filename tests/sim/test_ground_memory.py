"""The ground texture is rendered in blocks: its peak memory is a small multiple of the final
uint8 image, whatever the field's size (`fieldcount simulate calm` peaked at 1.56 GB when it
held full-size float images; 465 MB now)."""

from __future__ import annotations

import tracemalloc

import numpy as np

from fieldcount.sim import load_scenario
from fieldcount.sim.ground import render_ground
from fieldcount.sim.orchard import make_orchard


def _peak(rows_m: float) -> tuple[int, int]:
    sc = load_scenario("young")  # cover-crop strips and weeds: every layer of the ground
    rng = np.random.default_rng(0)
    o = make_orchard(sc.orchard, rng)
    x0, y0 = o.xy_enu.min(axis=0) - 5
    res_m = 0.03
    tracemalloc.start()
    tex = render_ground(o, sc.orchard, sc.sun, (x0, x0 + 60.0, y0, y0 + rows_m), res_m, rng)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return peak, sum(level.nbytes for level in tex.levels)


def test_ground_peak_memory_grows_with_the_texture_only():
    """Three times the rows: the peak grows by about the final image's growth (a full-size
    float32 BGR copy alone would add 4x that), not by float temporaries."""
    p1, f1 = _peak(30.0)
    p3, f3 = _peak(90.0)
    assert p3 - p1 < 2.0 * (f3 - f1), ((p3 - p1) / 1e6, (f3 - f1) / 1e6)
