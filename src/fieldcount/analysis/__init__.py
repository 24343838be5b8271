"""Analysis (pure, no file I/O): the planting grid's missing places, density grids, management
zones and the run's health verdict, from an inventory."""

from .analyse import Analytics, analyse, reproject
from .density import DensityGrid, density_grid
from .health import assess_health
from .zones import Zone, management_zones

__all__ = [
    "Analytics",
    "DensityGrid",
    "Zone",
    "analyse",
    "assess_health",
    "density_grid",
    "management_zones",
    "reproject",
]
