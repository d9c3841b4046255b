# Microsoft 7-Scenes (Kinect v1, 640x480, 30 Hz). `slam run --dataset`, `slam info`,
# `slam convert`, `slam batch` and benchmarks/redkitchen.py apply this file to every 7-Scenes
# folder (frame-*.color.jpg), under --config files and --set overrides
# (slam.sources.sensor_config_files).
#
# The frames come from two cameras, not registered to each other; each folder's
# camera-intrinsics.txt holds the dataset's nominal K (fx = fy = 585, cx = 320, cy = 240) for
# both. The source takes that K as the depth camera's; the colour camera is that K with the
# focal lengths times features.colour_focal_scale (frontend.features.colour_camera, zero
# baseline, same principal point).

# Fallback intrinsics when a folder has no camera-intrinsics.txt: the nominal K.
camera: {fx: 585.0, fy: 585.0, cx: 320.0, cy: 240.0, width: 640, height: 480}

features:
  # Colour focal length 525.505 px / the depth K's 585 px = 0.8983.
  # - 525.505 px: COLMAP structure from motion on the colour images (the focal length it
  #   re-estimated for redkitchen), Brachmann et al., "On the Limits of Pseudo Ground Truth in
  #   Visual Camera Re-Localization", ICCV 2021; ../shared/data/7scenes-redkitchen/README.md
  #   and pgt-sfm.tum there.
  # - Independent check: benchmarks/sevenscenes_consistency.py's edge alignment (colour Canny
  #   edges on the depth map's discontinuities, no poses used) puts colour offsets at 0.91 x
  #   the depth's (about 532 px) plus a 7 px shift, which this model (same principal point)
  #   does not carry.
  # Measured on redkitchen, 1000 frames, --detector none, AMD EPYC (`slam eval traj
  # trajectory.tum --gt groundtruth.tum --gt pgt-sfm.tum`), ATE RMSE SE(3) (Sim(3), scale):
  #   colour_focal_scale 1.0 (585 px):   4.37 cm (3.25, 1.051) KinectFusion, 4.56 cm (3.31, 1.054) SfM
  #   colour_focal_scale 0.8983 (this):  5.05 cm (5.05, 1.003) KinectFusion, 1.25 cm (1.09, 1.010) SfM
  #   colour_focal_scale 0.898:          4.43 cm (4.40, 1.008) KinectFusion, 1.67 cm (1.44, 1.014) SfM
  #   colour_focal_scale 0.8985:         5.07 cm (5.06, 1.004) KinectFusion, 1.23 cm (1.05, 1.011) SfM
  # (0.898, 0.8983 and 0.8985 lie within 0.3 px: so small a change moves these figures by up to 6 mm.)
  # The KinectFusion poses track the depth with 585 px and cannot tell anything below about
  # 5 cm (the two references disagree by 4.96 cm); the SfM poses are the colour camera's.
  # Not taken (a depth K needs a source change; measured with the colour camera at 525.3-525.5 px):
  #   depth camera at 575.8 px (the openni driver's nominal Kinect depth focal, not measured on
  #   these frames), two runs: 4.87 and 4.96 cm KinectFusion, 1.10 and 1.04 cm SfM (Sim(3)
  #   scale 1.005, 1.001): lower on both references than the three runs at 585 px above, and
  #   the SfM scale then agrees; a candidate for the depth camera's own intrinsics.
  #   depth x 1.012 (the SfM reference's Sim(3) scale, so fitted to it): 5.07 cm KinectFusion,
  #   1.10 cm (1.09, 0.998) SfM, which is the Sim(3) figure above: a depth scale buys nothing
  #   a Sim(3) alignment does not show.
  colour_focal_scale: 0.8983
