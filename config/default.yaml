# Default configuration. Every tunable number of the pipeline lives here, with its unit.
# Sensor/dataset files (tum-freiburg1.yaml, 7scenes.yaml, ...) override parts of it; so do
# `--config FILE` and `--set section.key=value`. `slam config-reference` lists every key.

source:
  rgb_topic: null            # override the automatically chosen colour topic
  depth_topic: null          # override the automatically chosen depth topic
  info_topic: null           # override the automatically chosen CameraInfo topic
  sync_tolerance_s: 0.02     # colour/depth pairing: nearest stamp within this tolerance, s
  max_frames: null           # read at most this many frames (null = all)
  tum_depth_scale: 5000.0    # TUM depth PNGs: value per metre
  sevenscenes_fps: 30.0      # 7-Scenes folders have no stamps: frame i is at i / fps, s

# Fallback intrinsics, used only when the source carries none (no CameraInfo, no
# camera-intrinsics.txt). null = none; a source without intrinsics is then an error.
camera: null
