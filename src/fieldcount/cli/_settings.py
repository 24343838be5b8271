"""The preset and detector options shared by ``process`` and ``detect``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

from ..config import Settings, load_preset

__all__ = ["detector_options", "run_settings"]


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


def run_settings(preset: str | None, detector: str | None) -> Settings:
    """The settings of a run: the preset (or the defaults) with ``--detector`` applied."""
    return load_preset(preset, detector)
