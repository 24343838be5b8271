"""Exporters of GIS layers."""

from .gis import geojson_layers, write_layers

__all__ = ["geojson_layers", "write_layers"]
