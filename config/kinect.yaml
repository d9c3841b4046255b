# A generic Kinect v1 / Asus Xtion at 640x480, for bags recorded without CameraInfo.
camera: {fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5, width: 640, height: 480}
