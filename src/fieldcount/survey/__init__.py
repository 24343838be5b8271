"""Survey: tracks to trees, cross-pass merge, the inventory."""

from .trees import Inventory, TrackTrees, build_inventory, merge_tracks, tracks_to_points

__all__ = ["Inventory", "TrackTrees", "build_inventory", "merge_tracks", "tracks_to_points"]
