"""Semantic RGB-D SLAM: the application package (CLI, configuration, sources, pipeline, evaluation).

Importing `slam` is cheap: heavy modules (open3d, gtsam, torch, rosbags) are imported by the
modules that need them, never here, so `slam --help` is instant and stages may import
`slam.types` and `slam.config` without pulling in the application.
"""

__version__ = "0.1.0"
