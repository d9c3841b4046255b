# TUM RGB-D, freiburg2 Kinect.
camera: {fx: 520.9, fy: 521.0, cx: 325.1, cy: 249.7, width: 640, height: 480}
