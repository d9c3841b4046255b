# Microsoft 7-Scenes (Kinect v1, 640x480, 30 Hz). `slam run --dataset`, `slam info`,
# `slam convert`, `slam batch` and benchmarks/redkitchen.py apply this file to every 7-Scenes
# folder (frame-*.color.jpg), under --config files and --set overrides
# (slam.sources.sensor_config_files).
#
# The frames come from two cameras, not registered to each other; each folder's
# camera-intrinsics.txt holds the dataset's nominal K (fx = fy = 585, cx = 320, cy = 240) for
# both. The source (slam/sources/sevenscenes.py) takes that K's principal point for both and
# the focal lengths below: the depth camera's lifts depth, the colour camera's projects the
# features (zero baseline; depth read where the colour ray meets the depth image,
# frontend.features.lift_to_3d). `slam info` shows both.

# Fallback intrinsics when a folder has no camera-intrinsics.txt: the nominal K.
camera: {fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0, width: 640, height: 480}

source:
  # Colour camera 525.505 px: COLMAP structure from motion on the colour images (the focal
  # length it re-estimated for redkitchen), Brachmann et al., "On the Limits of Pseudo Ground
  # Truth in Visual Camera Re-Localization", ICCV 2021; ../shared/data/7scenes-redkitchen/README.md
  # and pgt-sfm.tum there. Independent check: benchmarks/sevenscenes_consistency.py's edge
  # alignment (colour Canny edges on the depth map's discontinuities, no poses used) puts colour
  # offsets at 0.91 x the depth's (about 532 px) plus a 7 px shift, which this model (same
  # principal point) does not carry.
  sevenscenes_colour_focal_px: 525.505
  # Depth camera 575.8 px: the OpenNI driver's default Kinect v1 depth focal length (not the
  # dataset's nominal 585, which KinectFusion tracked with). On these frames it lowers the error
  # against both references and brings the SfM reference's Sim(3) scale to 1.005 (1.010 at 585).
  sevenscenes_depth_focal_px: 575.8
  # Measured on redkitchen, 1000 frames, --detector none, AMD EPYC (`slam eval traj
  # trajectory.tum --gt groundtruth.tum --gt pgt-sfm.tum`), ATE RMSE SE(3) (Sim(3), scale):
  #   depth 585, colour 585 (the file's K for both): 4.37 cm (3.25, 1.051) KinectFusion, 4.56 cm (3.31, 1.054) SfM
  #   depth 585, colour 525.5:                       5.05 cm (5.05, 1.003) KinectFusion, 1.25 cm (1.09, 1.010) SfM
  #   depth 575.8, colour 525.505 (this file):       4.87 cm (4.87, 0.998) KinectFusion, 1.11 cm (1.06, 1.005) SfM
  #   (4.81 cm and 1.10 cm, 30 loops, after the forward loop expansion by projection)
  # (a colour focal change of 0.3 px moves these figures by up to 6 mm.) The KinectFusion poses
  # track the depth with 585 px and cannot tell anything below about 5 cm (the two references
  # disagree by 4.96 cm); the SfM poses are the colour camera's.
  # Not taken: depth x 1.012 (the SfM reference's Sim(3) scale, so fitted to it) gave 5.07 cm
  # KinectFusion and 1.10 cm (1.09, 0.998) SfM at depth 585, which is the Sim(3) figure above:
  # a depth scale buys nothing a Sim(3) alignment does not show.
