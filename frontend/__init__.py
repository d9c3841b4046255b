"""The SLAM frontend: ORB features with depth (features), PnP (pnp), frame-to-keyframe visual
odometry with a KISS-ICP fallback (odometry, icp), keyframe selection (keyframes), an online binary
vocabulary (vocabulary), bag-of-words place recognition (bow) and loop verification (loops)."""
