# Microsoft 7-Scenes (Kinect v1, 640x480, 30 Hz). Folders carry camera-intrinsics.txt; this
# is the fallback when one is missing.
camera: {fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0, width: 640, height: 480}
