# TUM RGB-D, freiburg1 Kinect (ROS default calibration of the depth-registered images).
camera: {fx: 517.3, fy: 516.5, cx: 318.6, cy: 255.3, width: 640, height: 480}
