"""Saved maps: what a run leaves for later runs (`map/` beside its outputs), and reading it back.

format.py writes and reads the folder (docs/map-format.md); saved_map.py is the value a run's
stages become (`SavedMap`) and what a reader gets back.
"""

from slam.maps.saved_map import MapKeyframe, SavedMap, check_camera, saved_map_from_run
from slam.maps.format import MAP_FORMAT, MAP_VERSION, read_map, resolve_map_dir, write_map

__all__ = ["MAP_FORMAT", "MAP_VERSION", "MapKeyframe", "SavedMap", "check_camera", "read_map", "resolve_map_dir", "saved_map_from_run", "write_map"]
