"""Exporters: GIS layers, the density GeoTIFF, the HTML report."""

from .gis import geojson_layers, write_layers, write_shapefile
from .raster import write_density_tif

__all__ = ["geojson_layers", "write_layers", "write_shapefile", "write_density_tif"]
