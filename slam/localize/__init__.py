"""Localisation against what an earlier run left: `slam localize --map RUN_DIR` (in_map.py,
map_tracker.py: the saved map of slam/maps/) and `slam localize --landmarks LANDMARKS.json`
(from object landmarks alone)."""
