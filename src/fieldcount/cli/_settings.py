"""The preset and detector options shared by ``process`` and ``detect``."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import click

from ..config import Settings, load_preset

__all__ = ["detector_options", "dem_option", "run_settings"]


def detector_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--preset`` (a shipped preset name or a TOML file) and ``--detector``."""
    f = click.option(
        "--detector",
        type=click.Choice(["classical", "learned"]),
        default=None,
        help="Detection backend (default: the preset's, else learned).",
    )(f)
    return click.option(
        "--preset",
        default=None,
        help="Pipeline preset: a shipped name (bare_soil, cover_crop, palms, forest, oil_palm) "
        "or a TOML file.",
    )(f)


def dem_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--dem``: the ground as a DEM GeoTIFF (``geolocation.ground = "dem"``)."""
    return click.option(
        "--dem",
        "dem_path",
        default=None,
        type=click.Path(dir_okay=False),
        help="The ground as a DEM GeoTIFF (any CRS, heights AMSL): each frame geotagged on it "
        "(default: the home altitude's plane; the crowns' heights are measured against the "
        "ground's own parallax either way).",
    )(f)


def run_settings(preset: str | None, detector: str | None, dem_path: str | None = None) -> Settings:
    """The settings of a run: the preset (or the defaults) with ``--detector`` and ``--dem``
    applied."""
    st = load_preset(preset, detector)
    if dem_path:
        geo = dataclasses.replace(st.geolocation, ground="dem", dem_path=str(dem_path))
        st = dataclasses.replace(st, geolocation=geo)
    return st
