# Default configuration. Every tunable number of the pipeline lives here, with its unit.
# Sensor/dataset files (tum-freiburg1.yaml, 7scenes.yaml, ...) override parts of it; so do
# `--config FILE` and `--set section.key=value`. `slam config-reference` lists every key.

source:
  rgb_topic: null            # override the automatically chosen colour topic
  depth_topic: null          # override the automatically chosen depth topic
  info_topic: null           # override the automatically chosen CameraInfo topic
  sync_tolerance_s: 0.02     # colour/depth pairing: nearest stamp within this tolerance, s
  frames: null               # frames "A:B" of the sequence (quoted), Python slice rules, stamps unchanged (null = all)
  max_frames: null           # read at most this many frames, after `frames` (null = all)
  tum_depth_scale: 5000.0    # TUM depth PNGs: value per metre
  sevenscenes_fps: 30.0      # 7-Scenes folders have no stamps: frame i is at i / fps, s
  sevenscenes_depth_focal_px: null   # 7-Scenes depth camera's focal length (fx = fy); null = camera-intrinsics.txt's, px
  sevenscenes_colour_focal_px: null  # 7-Scenes colour camera's focal length (fx = fy, same principal point); null = the depth camera's, px
  prefetch_frames: 4         # frames decoded (and their ORB features extracted) ahead by a background thread (0 = in the main loop), frames

# Fallback intrinsics, used only when the source carries none (no CameraInfo, no
# camera-intrinsics.txt). null = none; a source without intrinsics is then an error.
camera: null

# The depth camera's noise model, one for the whole run: sigma(z) = base + quadratic * z^2. The
# odometry's 3D residuals and depth checks, the bundle adjustment's depth factors and the object
# landmarks' centroids use it.
depth_noise:
  base_m: 0.002              # depth sigma at zero range, m
  quadratic_per_m: 0.0025    # depth sigma growth with the square of the depth, 1/m

# ORB features on the colour image, lifted to 3D with the depth map (frontend/features.py).
features:
  max_features: 1000         # ORB keypoints per frame, count
  scale_factor: 1.2          # ORB pyramid scale between levels, ratio
  pyramid_levels: 8          # ORB pyramid levels, count
  fast_threshold: 20         # FAST corner threshold, grey levels
  image_scale: 1.0           # detect on the grey image resized by this factor, ratio
  min_depth_m: 0.3           # depth below this is no depth, m
  max_depth_m: 4.5           # depth beyond this is no depth, m
  depth_window_px: 2         # half-size of the depth window checked around a keypoint, px
  max_depth_spread: 0.04     # no depth where the window's (max-min)/depth exceeds this (edges), ratio
  opencv_threads: 2          # cv2.setNumThreads for the run: features, matching, optical flow, ONNX detector (0 = OpenCV default), count
  colour_focal_scale: 1.0    # colour camera focal / the source's (depth) intrinsics; 1 = registered images, ratio

# Frame-to-keyframe visual odometry, KISS-ICP depth fallback (frontend/odometry.py, icp.py).
# Edge sigmas: rotation rad, translation m.
odometry:
  match_ratio: 0.85          # Lowe ratio between best and second match, ratio
  max_hamming_bits: 64       # largest descriptor distance of a match, bits
  prior_gate_px: 50.0        # drop matches farther than this from the motion prior's prediction, px
  ransac_reprojection_px: 3.0  # PnP RANSAC inlier threshold, px
  ransac_iterations: 100     # PnP RANSAC iterations, count
  ransac_confidence: 0.99    # PnP RANSAC confidence, probability
  refine_iterations: 8       # Gauss-Newton refinement iterations, count
  huber_px: 2.0              # Huber threshold of the refinement, px
  min_inliers: 20            # fewest PnP inliers for a tracked frame, count
  symmetric_refinement: true # average the PnP pose with the reverse refinement (frame depth -> keyframe pixels)
  # 3D residuals where depth is registered to colour: synthetic ATE 1.45 -> 1.07 cm; a frame whose
  # depth the input checks doubt (desync, noise) or that disagrees with the keyframe's stays pixels-only
  depth_residual: auto       # add 3D point-to-point residuals (both depths) to the PnP refinement; auto: when depth is registered to colour (not 7-Scenes)
  guided_radius_px: 0.0       # then match the keyframe's points by projection within this radius (x scale) and refine (ATE: default synthetic 1.08 -> 0.87 cm, seed-1 1.52 -> 1.71, 7-Scenes 4.51 -> 4.65; 2x slower odometry); 0 = off, px
  depth_max_median_sigma: 2.0  # 3D residuals only when both depths agree at the pixels' pose (median residual), sigmas
  min_sigma_rot_rad: 0.002   # floor of an odometry edge's rotation sigma, rad
  min_sigma_trans_m: 0.003   # floor of an odometry edge's translation sigma, m
  sigma_scale: 9.0           # factor on the PnP covariance sigmas (correlated errors, depth/colour misalignment), ratio
  icp_fallback: true         # use KISS-ICP on the depth cloud when features fail
  icp_stride_px: 4           # depth image subsampling for the ICP cloud, px
  icp_min_range_m: 0.3       # KISS-ICP data.min_range, m
  icp_max_range_m: 5.0       # KISS-ICP data.max_range (its default is 100 m for LiDAR), m
  icp_voxel_size_m: 0.05     # KISS-ICP mapping.voxel_size, m
  icp_max_points_per_voxel: 20  # KISS-ICP mapping.max_points_per_voxel, count
  icp_initial_threshold_m: 0.1  # KISS-ICP adaptive_threshold.initial_threshold, m
  icp_min_motion_m: 0.01     # KISS-ICP adaptive_threshold.min_motion_th, m
  icp_max_iterations: 50     # KISS-ICP registration.max_num_iterations, count
  icp_min_points: 500        # fewest valid depth points for ICP, count
  icp_max_correction_m: 0.15 # reject an ICP pose farther than this from the prior, m
  icp_max_correction_deg: 10.0  # reject an ICP pose rotated more than this from the prior, deg
  icp_sigma_rot_rad: 0.02    # rotation sigma of an ICP odometry edge, rad
  icp_sigma_trans_m: 0.03    # translation sigma of an ICP odometry edge, m
  fallback_fitness_distance_m: 0.05  # fallback check (frontend/fallback_check.py): a frame depth point within this of the keyframe's cloud fits, m
  check_inlier_fraction: 0.25 # a PnP pose with fewer inliers than this x the keyframe's reference is checked as a fallback pose is (0 = never), fraction
  fallback_min_fitness: 0.4  # fallback check: fewest frame depth points that fit the keyframe's cloud at the fallback pose, fraction
  fallback_min_overlap: 0.3  # fallback check: fewest keyframe pixels that land in the frame at the fallback pose, fraction
  fallback_min_ncc: 0.5      # fallback check: lowest grey-value correlation between keyframe and frame at the fallback pose, -1..1
  fallback_min_gradient: 2.0 # fallback check: only keyframe pixels with at least this grey gradient (shrunk image) enter the correlation, grey levels/px
  fallback_min_textured_px: 100  # fallback check: fewer textured pixels than this in the frame and the correlation abstains (geometry decides), count
  fallback_image_scale: 0.25 # fallback check: images shrunk by this for the photometric check, factor
  max_jump_m: 0.3            # a tracked pose farther than this from the motion prior is a jump (lost), m
  max_jump_deg: 30.0         # a tracked pose turned more than this from the motion prior is a jump (lost), deg

# When the tracked frame becomes a keyframe (frontend/keyframes.py).
keyframes:
  max_translation_m: 0.25    # new keyframe after this much motion from the keyframe, m
  max_rotation_deg: 15.0     # new keyframe after this much rotation from the keyframe, deg
  min_inliers: 50            # new keyframe when PnP inliers against the keyframe fall below this, count
  min_inlier_fraction: 0.55  # ... or below this fraction of the first tracked frame's inliers, ratio
  max_frames: 150            # new keyframe after this many frames at the latest, count
  min_frames: 2              # no new keyframe sooner (unless tracking degrades), count
  # Map reuse (frontend/reuse.py): where an earlier keyframe covers the view, tracking switches to
  # it instead of making a new keyframe, joined by one gated edge per new keyframe pair. Off by
  # default: the loop-detection evaluation counts loops found at revisits, which reuse replaces;
  # a robot that keeps touring the same rooms turns it on (benchmarks/long_run.py --set keyframes.reuse=true).
  reuse: false               # track against an earlier keyframe on revisits instead of making a new one
  reuse_max_distance_m: 0.3  # candidate: graph pose this close to the frame's, m
  reuse_max_rotation_deg: 20.0  # ... optical axis within this angle, deg
  reuse_candidates: 2        # nearest candidates tried per keyframe decision, count
  reuse_min_inliers: 80      # fewest PnP inliers against the earlier keyframe, count
  reuse_min_inlier_fraction: 0.3  # ... and this fraction of the current keyframe's first-frame inliers, ratio
  reuse_refresh_keyframes: 50  # re-read all keyframe poses for the search after this many new keyframes (and after loops), count

# Bag-of-words loop detection and geometric verification (frontend/vocabulary.py, bow.py, loops.py).
loops:
  enabled: true              # detect loops at all
  word_radius_bits: 48       # a descriptor joins the nearest word within this distance, else founds one, bits
  bow_features: 400          # strongest keypoints of a keyframe that enter its bag of words, count
  vocabulary_index_min_words: 65536  # from this many words on, search a FAISS binary HNSW index (0: always), count
  vocabulary_hnsw_neighbours: 16     # HNSW links per word (FAISS M), count
  vocabulary_hnsw_ef_search: 64      # HNSW search beam width (FAISS efSearch), count
  vocabulary_hnsw_ef_construction: 40  # HNSW construction beam width (FAISS efConstruction), count
  exclude_recent_s: 10.0     # no candidates from the last this many seconds, s
  normalization_keyframes: 3 # normalise by the best score against this many most recent keyframes, count
  min_reference_score: 0.01  # skip the query when its score against recent keyframes is below this, score
  min_normalized_score: 0.15 # least BoW score / recent-keyframe score of a candidate, ratio
  min_common_words: 0.03     # least shared words of a candidate, fraction of the query's words
  island_keyframes: 3        # candidates within this many keyframe ids form one island, count
  temporal_consistency: 2    # consecutive queries whose islands agree before verification, count
  max_islands: 3             # best islands followed and verified per query, count
  max_verifications: 3       # keyframes of an island verified per query (until one passes), count
  expand_neighbours: 2       # after a loop q -> m, the next keyframe closing none is verified against m's neighbours (this many each side; 0 = off), count
  expand_backward: true      # after a loop q -> m, the keyframe before q (when it closed none) is verified against m's neighbours, matched by projection from the loop's pose
  guided_radius_px: 12.0     # backward expansion: a match by projection lies within this of the predicted pixel (x pyramid scale), px
  guided_max_hamming_bits: 96  # backward expansion: largest descriptor distance of a match by projection, bits
  verify_previous_query: true  # an island just become consistent is also verified for the previous keyframe
  match_ratio: 0.85          # Lowe ratio of the verification matches, ratio
  max_hamming_bits: 64       # largest descriptor distance of a verification match, bits
  ransac_reprojection_px: 4.0  # verification PnP RANSAC inlier threshold, px
  ransac_iterations: 500     # verification PnP RANSAC iterations, count
  rigid_ransac_iterations: 200  # 3D-3D RANSAC iterations that seed the verification PnP, count
  depth_agreement_ratio: 0.05  # matched 3D points of two keyframes agree when this close, fraction of their depth, ratio
  min_depth_agreement: 0.6   # least fraction of a loop's inliers (depth in both) whose 3D points agree, ratio
  min_inliers: 40            # fewest PnP inliers of a verified loop, count
  min_inlier_fraction: 0.25  # fewest inliers / matches of a verified loop, ratio
  max_translation_m: 0.75    # reject a loop whose relative pose moves more than this (a revisit is within 0.75 m, as the loop evaluation counts it), m
  max_rotation_deg: 45.0     # reject a loop turning more than this (a revisit is within 45 deg, as the loop evaluation counts it), deg
  wide_rotation_deg: 35.0    # a loop turning more must show an accurate pose (ORB is not affine invariant; wide poses err 3-6 deg), deg
  wide_depth_agreement_ratio: 0.015  # ... its inliers' 3D points agree this closely (fraction of depth; min_depth_agreement of them), ratio
  min_sigma_rot_rad: 0.01    # floor of a loop's rotation sigma, rad
  min_sigma_trans_m: 0.02    # floor of a loop's translation sigma, m
  sigma_scale: 9.0           # factor on the loop PnP covariance sigmas, ratio

# Tracking loss: while lost, every frame is tried against the keyframe database (bag of words +
# the loop verification); after timeout_s a new map segment starts, joined later by two agreeing loops.
relocalisation:
  enabled: true              # try lost frames against the keyframe database
  timeout_s: 2.0             # lost this long without relocalising: a new map segment starts, s
  min_features: 40           # fewest keypoints with depth of a lost frame that is tried or starts a segment, count
  max_candidates: 3          # best bag-of-words candidates verified per lost frame, count
  min_common_words: 0.05     # least shared words of a candidate, fraction of the frame's words
  max_speed_m_s: 1.0         # a relocalised pose / merged segment start lies within max_speed x time lost + margin of the last pose (0 = no bound), m/s
  prior_margin_m: 0.5        # the distance added to that bound, m
  merge_neighbours: 2        # a loop between segments is confirmed by verifying its keyframes' neighbours (this many each side), count

# `slam localize --map` (slam/localize/): tracking a sequence against a saved map, read-only.
localize:
  map_every_frames: 4        # while the odometry tracks, verify a frame against the map every this many frames, frames
  map_retry_frames: 8        # after a failed map verification the next one (and global relocalisation) waits this long, frames
  global_retry_s: 1.0        # while odometry carries the pose outside the map, global relocalisation at most once per this long, s
  max_relocalisation_jump_m: 0.5 # a global relocalisation while odometry carries a map pose counts within this distance of it, m
  anchor_window: 10          # an odometry chain's place in the map: the mean of its last this many map verifications, count
  map_candidates: 2          # nearest map keyframes a localised frame is verified against (by projection from its predicted pose), count
  local_map_keyframes: 4     # ... first against the points of this many nearest map keyframes together (a local map; 1 = off), count
  map_radius_m: 1.5          # a map keyframe is a candidate within this distance of the predicted camera position, m
  map_max_angle_deg: 60.0    # ... and with its optical axis within this angle of the predicted one, deg
  confirm: true              # a global relocalisation counts once the next frame verifies against the map too
  max_odometry_s: 10.0       # odometry alone poses frames for at most this long after the last map pose (0 = never), s
  # --landmarks (localisation from object landmarks alone, docs/localisation.md)
  landmark_seconds: 3.0          # the local landmarks come from a run over the source's first this many seconds, s
  landmark_min_observations: 2   # the local run keeps landmarks seen by this many of its keyframes (its landmarks.min_observations), keyframes
  landmark_match_radius_m: 0.4   # a local landmark matches a same-class map landmark this close to its placed centroid, m
  landmark_pair_tolerance_m: 0.3 # map pairs (triplets) seed a hypothesis when their separations agree with the local ones within this, m
  landmark_min_baseline_m: 0.3   # a local pair seeds hypotheses only when this far apart across up, m
  landmark_sigma_floor_m: 0.1    # added (squared) to each centroid covariance in the fit (partial views), m
  landmark_use_up: true          # with up in both files: 2 points + up hypotheses, up vectors kept aligned (else triplets, 6 DoF)
  landmark_up_sigma_deg: 3.0     # sigma of the prior that the two files' up vectors agree, deg
  landmark_min_matches: 3        # fewest matched landmarks of a localisation, count
  landmark_min_matched_fraction: 0.6 # a localisation matches at least this fraction of the local landmarks, ratio
  landmark_max_rms_m: 0.2        # largest RMS centroid residual of a localisation, m
  landmark_min_margin: 1         # the best placement matches this many more landmarks than the second best distinct one, count
  landmark_max_missing: 0        # most map landmarks the placement puts where the local depth sees free space, count
  landmark_free_margin_m: 0.3    # a box point is seen through when the depth lies this much beyond it (met within it), m
  landmark_free_fraction: 0.8    # a keyframe sees free space at a landmark when this fraction of its telling box points are seen through, ratio
  landmark_free_min_views: 2     # a landmark is missing when this many keyframes (and more than half of those that tell) see free space at it, keyframes
  landmark_max_hypotheses: 20000 # most hypotheses scored (a seeded random subset above), count
  landmark_refine_modes: 5       # best-scoring distinct placements refined and compared, count
  landmark_distinct_m: 0.5       # placements are distinct when they put the local landmarks' centre this far apart ..., m
  landmark_distinct_deg: 20.0    # ... or turn this far apart, deg
  landmark_max_log10_nfa: 0.0    # largest log10 of the expected number of placements as good by chance (a contrario), -

# Extra pose-graph edges from each new keyframe to earlier non-consecutive keyframes it overlaps
# (frontend/covisibility.py). Sigmas: rotation rad, translation m.
covisibility:
  enabled: true              # add covisibility edges at all
  window_keyframes: 4        # earlier keyframes (before the odometry predecessor) tried per new keyframe, count
  match_ratio: 0.85          # Lowe ratio of the matches, ratio
  max_hamming_bits: 64       # largest descriptor distance of a match, bits
  prior_gate_px: 30.0        # drop matches farther than this from the graph's predicted pose, px
  ransac_reprojection_px: 3.0  # PnP RANSAC inlier threshold, px
  ransac_iterations: 100     # PnP RANSAC iterations, count
  refine_iterations: 8       # Gauss-Newton refinement iterations, count
  huber_px: 2.0              # Huber threshold of the refinement, px
  min_inliers: 60            # fewest PnP inliers of an edge, count
  max_correction_m: 0.08     # drop an edge farther than this from the graph's pose, m
  max_correction_deg: 4.0    # drop an edge turning more than this from the graph's pose, deg
  sigma_scale: 9.0           # factor on the PnP covariance sigmas, ratio
  min_sigma_rot_rad: 0.002   # floor of an edge's rotation sigma, rad
  min_sigma_trans_m: 0.003   # floor of an edge's translation sigma, m

# Dense refinement (frontend/dense.py): each new keyframe aligned with its recent predecessors by
# Open3D's RGB-D odometry (hybrid photometric + depth term, image pyramid), from the sparse pose;
# a result that agrees with it replaces the sparse relative pose in the pose graph (docs/dense.md).
dense:
  enabled: true              # align each new keyframe densely with its recent predecessors
  unregistered_depth: false  # align also where depth is not registered to colour (7-Scenes: follows the depth camera, SfM ATE 1.10 -> 3.86 cm)
  neighbours: 2              # last keyframes kept and aligned with each new keyframe (the predecessor; the older one bridges a refused edge: seed-1 keyframe ATE 0.30 cm with 1, 0.11 with 2), count
  refine_frames: false       # also align every tracked frame with its keyframe (one alignment per frame)
  scale: 0.5                 # image scale of the alignment (0.5: 320x240 from 640x480), ratio
  iterations_per_level: [5, 3, 3]  # keyframe alignment: Gauss-Newton iterations per pyramid level, coarsest first (its length: the levels), count
  frame_iterations_per_level: [3]  # frame alignment (refine_frames): iterations per pyramid level, coarsest first, count
  max_depth_spread_m: 0.05   # a downsampled depth pixel is dropped when its source depths spread (std) more than this (a depth edge), m
  depth_diff_max_m: 0.03     # largest depth difference of a correspondence, m
  min_depth_m: 0.3           # depth below this is ignored, m
  max_depth_m: 4.0           # depth beyond this is ignored, m
  min_correspondence_fraction: 0.2  # refuse an alignment with fewer pixels in correspondence, fraction of the image
  max_correction_m: 0.08     # refuse an alignment moving the sparse estimate farther than this (3 cm refused true corrections of 3-4 cm sparse errors), m
  max_correction_deg: 3.0    # refuse an alignment turning the sparse estimate more than this, deg
  convergence_check: false   # one more pass after each keyframe alignment; refuse it when that still moves it (+130 ms CPU per keyframe; refused none on the synthetic walks)
  max_final_step_m: 0.002    # refuse a keyframe alignment that one more pass moves farther than this (not converged), m
  max_final_step_deg: 0.05   # refuse a keyframe alignment that one more pass turns more than this (not converged), deg
  point_sigma_m: 0.01        # per-pixel sigma scaling Open3D's information matrix into edge sigmas, m
  min_sigma_rot_rad: 0.0005  # floor of a dense edge's rotation sigma, rad
  min_sigma_trans_m: 0.001   # floor of a dense edge's translation sigma, m

# The final bundle adjustment (frontend/tracks.py, backend/graph.py): the keyframe pairs joined in
# the graph are matched again, matches that agree with the graph's poses form point tracks, and
# keyframe poses and track points are optimised together with the pose graph once at the end.
# Default synthetic ATE 1.08 -> 0.78 cm, seed-1 house 1.52 -> 1.37, 7-Scenes 4.51 -> 4.40 (+2.5 s per 1000 frames).
bundle:
  enabled: true              # bundle-adjust keyframes and point tracks once at the end of a run
  max_keyframes: 3000        # skip it for a graph of more keyframes (its cost grows with the map: long runs without map reuse), count
  match_ratio: 0.85          # Lowe ratio of the matches between keyframes, ratio
  max_hamming_bits: 64       # largest descriptor distance of a match, bits
  gate_px: 1.0               # a match agrees with the graph when its 3D point reprojects this close (x pyramid scale), px
  min_observations: 2        # fewest keyframes seeing a track, count
  pixel_sigma_px: 1.0        # keypoint sigma at the finest pyramid level (x scale), px
  huber_px: 2.0              # Huber threshold of the reprojection factors, sigmas
  unregistered_depth_sigma_scale: 3.0  # depth sigmas times this where depth is not registered to colour (7-Scenes), ratio
  max_iterations: 30         # Levenberg-Marquardt iterations of each pass, count
  outlier_probability: 0.95  # after a pass, observations over this chi-square quantile (2 or 3 dof) are dropped, probability
  outlier_passes: 0          # passes followed by outlier removal before the last one (the 1 px gate leaves almost none: 1 of 20,579 on 7-Scenes), count

# GTSAM pose graph over keyframes (backend/graph.py). Sigmas: rotation rad, translation m.
backend:
  prior_rotation_sigma_rad: 1.0e-6   # prior on the first keyframe, rotation 1-sigma, rad
  prior_translation_sigma_m: 1.0e-6  # prior on the first keyframe, translation 1-sigma, m
  loop_robust_kernel: cauchy         # robust M-estimator on loop factors: cauchy, huber, dcs, none
  loop_robust_width: 1.0             # robust kernel parameter, whitened units (sigmas)
  loop_gate_probability: 0.999       # chi-square (6 dof) quantile of the loop consistency gate
  loop_check_max_iterations: 50      # Levenberg-Marquardt iterations of a loop's trial optimisation
  loop_update_iterations: 2          # iSAM2 update iterations after an accepted loop
  relinearize_threshold: 0.05        # iSAM2 relinearisation threshold, rad or m (tangent delta)
  relinearize_skip: 1                # iSAM2 relinearises every N updates
  final_optimisation: true          # one batch LM optimisation of the whole graph at the end of a run
  landmark_robust_kernel: cauchy     # robust M-estimator on landmark observation factors: cauchy, huber, dcs, none
  landmark_robust_width: 1.345       # landmark robust kernel parameter, whitened units (sigmas)
  landmark_min_sigma_m: 2.0          # floor on each axis of a landmark observation's sigma in the graph (0.3: seed-1 ATE 1.5 -> 2.3 cm with ssd:rgb), m
  landmark_merge_sigma_m: 1.0e-3     # merged landmarks tied by a zero Point3 difference with this sigma, m
  merge_agreement_m: 0.1             # two loops between map segments confirm a merge when they agree this well, m
  merge_agreement_deg: 5.0           # the same in rotation, deg

# Evaluation (`slam eval traj`, `slam eval loops`).
evaluation:
  association_max_dt_s: 0.02         # stamp association: max |t_est - t_gt|, s (TUM tools' default)
  rpe_delta_frames: 1                # RPE over pose pairs this many poses apart
  rpe_delta_s: 1.0                   # second RPE over pose pairs this far apart, s
  loop_true_max_distance_m: 0.75     # a loop is true when GT camera centres are this close, m
  loop_true_max_angle_deg: 45.0      # ... and GT orientations differ by at most this, deg
  loop_min_time_gap_s: 10.0          # GT loop pairs are at least this far apart in time, s
  loop_pose_max_error_m: 0.10        # accepted loop's relative pose agrees with GT: translation, m
  loop_pose_max_error_deg: 5.0       # ... and rotation, deg
  landmark_match_distance_m: 0.5     # eval semantics: landmark matches a GT object of its class this close, m
  landmark_position: box_centre    # eval semantics compares box centres (box_centre) or centroids (centroid)
  landmark_min_gt_frames: 10         # GT objects boxed in fewer frames (within range) are not counted in recall, frames
  landmark_max_gt_distance_m: 4.0    # only frames with the camera this close to the box count for that, m (0: any)
  semantic_box_margin_m: 0.03        # map points within this of a GT object's box take its class, m
  semantic_class_aliases: {desk: table, tv: monitor}   # GT class -> project class (others by name)

# Semantics (semantics/): detectors, median-flow box tracking (thesis §4.2), per-point class
# distributions (§4.3), depth encodings (§4.1). Classes index `classes`; background comes last.
semantics:
  detector: none                 # none | onnx:MODEL.onnx | file:DETECTIONS.json
  classes: [chair, table, sofa, bed, monitor, cup, bottle, laptop, plant, book, keyboard,
            microwave, oven, sink, refrigerator, toilet, clock, vase]   # project classes
  class_map: coco_classes.yaml   # COCO name -> project class (a path, or a file in config/)
  score_threshold: 0.3           # detections below this score are dropped, [0, 1]
  nms_iou: 0.45                  # per-class NMS IoU threshold (SSD's 0.45, §3.1.3), [0, 1]
  onnx_input_size_px: 416        # square input of YOLOX-style ONNX models, px
  onnx_pad_value: 114            # letterbox padding of the ONNX input, grey level 0-255
  file_stamp_tolerance_s: 0.02   # file detector: nearest stamp within this, s
  detect_every_n_frames: 5       # detector every N frames (and on keyframes), frames
  track_match_iou: 0.7           # same-class detection above this IoU replaces a tracked box
  track_window_frames: 15        # moving average of tracked scores over W frames, frames
  track_min_score: 0.05          # tracked boxes below this score are dropped, [0, 1]
  track_grid_points: 10          # median flow: N x N grid of points per box, points per side
  track_lk_window_px: 11         # Lucas-Kanade window side, px
  track_lk_levels: 3             # Lucas-Kanade pyramid levels, levels
  track_fb_error_max_px: 2.0     # forward-backward error above this drops a point, px
  track_lk_error_max: 20.0       # LK patch error (mean |grey difference|) above this drops a point, 0-255
  track_max_residual_px: 10.0    # median |displacement - median| above this fails a track, px
  track_min_points: 4            # fewer surviving points than this fails a track, points
  track_min_box_px: 4.0          # boxes narrower/lower than this after clipping are dropped, px
  label_max_distance_m: 4.0      # no class distribution for depth beyond this, m
  label_voxel_size_m: 0.05       # voxel size of keyframe points and of the fused map, m
  label_pixel_stride: 2          # back-project every N-th depth pixel in u and v, px
  label_background_boost: 0.10   # pixels in no box: background score raised by 10 %, fraction
  label_max_box_score: 0.99      # box scores clipped to this, so no class reaches probability 0
  label_reanchor_tolerance_m: 0.002  # live map: re-fuse a keyframe after an optimisation moved it more than this, m
  eval_iou_threshold: 0.5        # `slam eval detections`: match at this IoU (§3.1.4), [0, 1]
  eval_ap_method: 11point        # AP: 11-point max-precision (thesis Table 3.2) | area (VOC 2010+)
  encoding_max_depth_m: 8.0      # depth encodings map [0, this] onto the colour scale, m
  overlay_grey_min: 0.6          # RGB-overlaid depth: grey shifted into [0.6, 1.4], lower end
  overlay_grey_max: 1.4          # ... upper end
  ssd_threads: 1                 # ssd and frcnn detectors: torch threads when built (0 = torch default), threads
  ssd_top_k: 200                 # ssd detector: candidates per class before NMS, boxes
  ssd_max_detections: 100        # ssd and frcnn detectors: detections per frame after NMS, boxes
  ssd_fusion: detection          # ssd:A,B fusion: detection (one NMS over both networks' boxes) | decision (average per default box)
  ssd_decision_weight: 0.5       # decision-level fusion: weight of network A, [0, 1]
  ssd_decision_class_weights: auto  # decision-level fusion: per-class weights of A: auto (A+B.fusion.json beside A) | none | PATH
  ssd_input_width_px: 160        # train-detector: network input width (frames are resized to it), px
  ssd_input_height_px: 120       # train-detector: network input height, px
  ssd_train_epochs: 30           # train-detector: passes over the training frames, epochs
  ssd_train_batch_size: 16       # train-detector: frames per iteration, frames
  ssd_train_lr: 0.01             # train-detector: AdamW peak learning rate (cosine to 1 %)
  ssd_train_weight_decay: 0.0001 # train-detector: AdamW weight decay
  ssd_train_warmup_iterations: 100  # train-detector: linear warm-up, iterations
  ssd_train_seed: 0              # train-detector: seed of init, order and augmentation
  ssd_train_threads: 2           # train-detector: torch.set_num_threads, threads
  ssd_train_max_minutes: 0.0     # train-detector: stop and save after this wall time (0 = none), min
  ssd_match_iou: 0.5             # train-detector: positive default boxes above this IoU, [0, 1]
  ssd_neg_pos_ratio: 3.0         # train-detector: hard negatives per positive, ratio
  ssd_min_box_px: 6.0            # train-detector: ignore boxes narrower/lower than this at input size, px
  ssd_aug_crop_prob: 0.5         # train-detector: random crop (zoom in) probability
  ssd_aug_crop_min_scale: 0.5    # train-detector: smallest crop side, fraction of the image side
  ssd_aug_flip_prob: 0.5         # train-detector: horizontal flip probability
  ssd_aug_brightness: 0.25       # train-detector: colour gain in [1 - x, 1 + x], fraction
  ssd_aug_contrast: 0.25         # train-detector: contrast factor in [1 - x, 1 + x], fraction
  ssd_aug_saturation: 0.25       # train-detector: saturation factor in [1 - x, 1 + x], fraction
  ssd_labels_stamp_tolerance_s: 0.02  # labelled folders: boxes.json entry of the nearest stamp within this, s
  frcnn_proposals: 40            # frcnn detector: RPN proposals scored by the box head per frame, boxes
  frcnn_input_width_px: 160      # train-detector --arch frcnn*: network input width (stored in the weights), px
  frcnn_input_height_px: 120     # train-detector --arch frcnn*: network input height, px
  frcnn_train_batch_size: 8      # train-detector --arch frcnn*: frames per iteration, frames
  frcnn_train_lr: 0.01           # train-detector --arch frcnn*: AdamW peak learning rate (cosine to 1 %)

# Object landmarks (semantics/landmarks.py): tracked boxes -> object observations per keyframe,
# associated across keyframes; their noise as pose-graph factors.
landmarks:
  session_min_expected_views: 3 # a prior session's landmark is gone when this many new-session keyframes had it in view and none saw it, count
  session_max_seen_fraction: 0.2 # ... and at most this fraction of them observed it, fraction
  session_max_move_m: 8.0    # a gone landmark moved to the nearest new-session landmark of its class within this (a room), m
  session_min_visible_fraction: 0.5 # in view: at least this fraction of the landmark box's projected rectangle inside the image, its centre within label_max_distance_m, fraction
  min_box_score: 0.3             # boxes below this (moving-average) score make no object observation
  centre_fraction: 0.5           # central part of a box (fraction of width/height) gives the reference depth
  nested_box_fraction: 1.0       # another class's box this much inside a box is nested: not the outer object
  reference_depth_percentile: 15.0  # reference depth: this percentile of the box centre's depths, %
  depth_band_factor: 0.75        # object points within this x the box's metric size of the reference depth
  depth_band_min_m: 0.15         # ... but at least this far, m
  cluster_radius_m: 0.08         # object points closer than this form one cluster, m
  min_points: 5                  # object observations with fewer points are dropped, points
  same_object_overlap: 0.5       # same-class boxes of a keyframe sharing this fraction of points are one object
  centroid_depth_sigma_extra_m: 0.003  # a centroid's depth sigma: depth_noise's at its depth plus this (box and segmentation errors), m
  view_sigma_fraction: 0.15      # centroid sigma from partial views: fraction of the observed extent
  view_sigma_min_m: 0.02         # ... at least this, m
  gate_probability: 0.99         # association / duplicate merge: chi-square (3 dof) quantile
  max_association_distance_m: 1.0  # never associate farther than this, m
  overlap_fraction: 0.5          # this fraction of points inside a same-class landmark's box also associates
  box_margin_m: 0.05             # landmark boxes grown by this on every side for that test, m
  duplicate_surface_fraction: 0.5  # never-co-observed same-class landmarks are one when this fraction of the smaller's points lie within cluster_radius_m of the other's, -
  min_observations: 3            # landmarks seen by fewer keyframes are not confirmed/exported, keyframes
  min_confidence: 0.4            # landmarks less confident than this are not confirmed/exported, ratio
  up_axis: z                     # world up axis for ground-plane extents: x y z -x -y -z none (3D PCA)
  extent_percentile: 1.0         # extents span percentiles p .. 100-p along each axis, %
  box_support_fraction: 0.5      # extent uses voxels that >= this fraction of the observations whose image holds them have in their box (0: off)
  ground_from_map: true          # at the end: up and floor from the map's horizontal surfaces (semantics/ground.py), -
  ground_normal_radius_m: 0.15   # map point normals from the 16 nearest neighbours, all within this radius, m
  ground_cone_deg: [45.0, 30.0, 20.0, 10.0, 5.0]  # up = mean of the normals within each angle of the last estimate in turn, deg
  ground_min_points: 100         # fewer horizontal points in a cone: prior up kept, no floor, points
  ground_floor_fraction: 0.3     # floor: lowest 2 cm height bin with this fraction of the fullest bin's count, ratio
  ground_min_camera_height_m: 0.3  # the floor lies at least this far below every keyframe camera, m
  floor_classes: [chair, table, sofa, bed, dresser, night stand, garbage bin, refrigerator, toilet, oven]  # boxes extend down to the floor (not tall ones: their tops are often out of view)
  floor_snap_max_m: 0.8          # ... when their bottom is at most this far above (or below) it (a table top seen without legs), m
  floor_band_m: 0.05             # with a floor: points at most this far above it are the floor, not the object (left out of the extent; a box that reached into the band extends to the floor when its bottom is within 2 x this), m
  reanchor_tolerance_m: 0.002    # recompute a landmark when a keyframe of it moved more than this, m
  extent_max_observations: 20    # extent from at most this many observations, spread over the history
  map_voxel_size_m: 0.03         # landmark world points voxelised at this size for the extent, m
  voxel_support_fraction: 0.3    # extent uses voxels seen by >= this fraction of the best voxel's observations

# The semantics stage of `slam run` (slam/semantic_stage.py).
semantic_stage:
  detect_on_keyframes: true      # detector also on every frame that becomes a keyframe, -
  track_image_scale: 1.0         # box tracking on the grey image resized by this factor, -
  stale_box_inside_fraction: 0.5 # unconfirmed tracked box overlapping a confirmed same-class box by this of the smaller: a drifted copy, left out, ratio
  up_axis_from_first_keyframe: true  # landmarks' up = first keyframe camera's -y snapped to a world axis (false: landmarks.up_axis)
  thumbnail_every_n_keyframes: 5 # thumbnail with tracked boxes of every N-th keyframe, keyframes
  max_thumbnails: 48             # thumbnails kept at most (then every other dropped, N doubled), count

synth:                           # the synthetic world generator (slam synth, slam demo)
  seed: 0                        # random seed of house, textures, path and noise
  session: 1                     # session of the same house: 1 = the original walk; K >= 2 other path, lighting, noise
  moved: 0                       # movable objects put on another free floor spot in this session, count
  removed: 0                     # movable objects taken out of the house in this session, count
  frames: 360                    # frames to render, count
  rooms: 2                       # rooms in a row joined by corridors, count
  width_px: 640                  # image width, px
  height_px: 480                 # image height, px
  fx_px: 525.0                   # focal length x (principal point at the image centre), px
  fy_px: 525.0                   # focal length y, px
  fps_hz: 15.0                   # frame rate, Hz
  start_stamp_s: 100.0           # stamp of the first frame, s
  speed_m_s: 0.35                # walking speed, m/s
  camera_height_m: 1.3           # mean camera height above the floor, m
  height_amplitude_m: 0.06       # slow up/down motion, m
  pitch_deg: -10.0               # mean pitch (negative looks down), deg
  pitch_amplitude_deg: 3.0       # pitch oscillation, deg
  roll_amplitude_deg: 2.0        # roll oscillation, deg
  path_lobe_radius_m: 0.65       # radius of the two touching loops walked in each room, m
  path_clearance_m: 0.35         # furniture keeps this distance from the loops, m
  look_outward_deg: 35.0         # largest turn of the view towards the walls, deg
  bare_wall_s: 0.0               # look straight at a bare wall this long in the first loop (0 = never), s
  identical_rooms: false         # furnish every room like the first: same size, furniture, layout, textures, posters
  path_smoothing_m: 0.1          # Gaussian smoothing of path corners (sigma along the path), m
  room_width_min_m: 5.2          # room size along the row, lower bound, m
  room_width_max_m: 6.2          # ... upper bound, m
  room_depth_min_m: 6.4          # room size across the row, lower bound, m
  room_depth_max_m: 7.0          # ... upper bound, m
  room_height_m: 2.6             # ceiling height, m
  corridor_length_m: 2.0         # corridor between two rooms, m
  corridor_width_m: 1.1          # corridor and door opening width, m
  texture_size_px: 256           # side of every procedural texture, texels
  ambient: 0.5                   # ambient light, fraction of albedo
  key_light: 0.45                # Lambert weight of the moving key light, fraction of albedo
  fill_light: 0.15               # Lambert weight of the opposite fill light, fraction of albedo
  light_gain_amplitude: 0.15     # light intensity varies by +- this, fraction
  light_period_s: 12.0           # period of the intensity variation, s
  light_azimuth_rate_deg_s: 4.0  # the key light's direction turns at this rate, deg/s
  colour_noise_std: 1.0          # Gaussian colour noise, grey levels
  depth_min_range_m: 0.4         # no depth closer than this, m
  depth_max_range_m: 4.5         # no depth beyond this, m
  depth_noise_base_m: 0.001      # sigma = base + quadratic * z^2: base, m
  depth_noise_quadratic_per_m: 0.0012  # sigma = base + quadratic * z^2: quadratic, 1/m
  depth_baseline_m: 0.075        # baseline of the disparity quantisation, m
  depth_subpixel: 8              # disparity quantised to 1/N px (0 = off), 1/px
  depth_max_incidence_deg: 78.0  # no depth at more oblique incidence, deg
  depth_edge_jump_ratio: 0.05    # neighbours differing by this fraction of depth form an edge, ratio
  depth_edge_dropout_prob: 0.7   # edge pixels without depth, probability
  depth_random_dropout_prob: 0.002  # any pixel without depth, probability
  visibility_stride_px: 4        # visible fraction computed on every N-th pixel, px
  min_box_pixels: 30             # objects covering fewer pixels get no 2D box, px
  revisit_min_gap_s: 4.0         # revisit pairs at least this far apart in time, s
  revisit_min_overlap: 0.5       # revisit pairs share at least this fraction of their views, fraction
  revisit_max_distance_m: 1.5    # revisit candidates: camera centres at most this far apart, m
  revisit_max_angle_deg: 60.0    # revisit candidates: view directions at most this far apart, deg
  revisit_depth_tolerance_m: 0.05  # shared point: depth difference within this, m
  revisit_stride_px: 8           # overlap on every N-th pixel, px

# The run report (report.html) and `slam view` (slam/report_html.py, slam/view.py).
report:
  dpi: 100                   # resolution of the report's plots, dots per inch
  max_thumbnails: 12         # keyframe thumbnails shown in the report's strip, count
  thumbnail_width_px: 200    # width of a keyframe thumbnail, px
  max_map_points: 200000     # semantic map points drawn (evenly subsampled beyond this), count
  view_width_px: 1200        # width of the `slam view` image, px
  view_height_px: 900        # height of the `slam view` image, px

# `slam batch` (slam/batch/): many sequences as Ray tasks.
batch:
  cpus_per_run: 1.0          # Ray CPUs each run reserves (--cpus-per-run): at most C / this runs at once on a node of C CPUs, CPUs
  max_retries: 3             # a run whose worker process dies is started again this many times (Ray max_retries), count
  reuse_workers: true        # a Ray worker runs one sequence after another (imports paid once; peak memory reset per run); false: a fresh process each
  worker_niceness: 0         # niceness of the local Ray instance's workers (Ray's default 15 yields the CPU to every other process); a cluster keeps its own, nice value
  stop_wait_s: 600.0         # after Ctrl-C, how long running runs may take to write their partial outputs, s

# Baselines of benchmarks/baselines.py, tuned for indoor range.
benchmarks:
  open3d_min_depth_m: 0.3    # Open3D odometry: depth below this is ignored, m
  open3d_max_depth_m: 4.0    # Open3D odometry: depth beyond this is ignored (and truncated), m
  open3d_depth_diff_max_m: 0.03  # Open3D odometry: largest depth difference of a correspondence (its default), m
  kiss_min_range_m: 0.3      # KISS-ICP data.min_range, m
  kiss_max_range_m: 4.5      # KISS-ICP data.max_range (its default is 100 m for LiDAR), m
  kiss_voxel_size_m: 0.04    # KISS-ICP mapping.voxel_size, m
  kiss_stride_px: 4          # depth image subsampling for the KISS-ICP cloud, px

# The rerun recording of `--rerun FILE.rrd` (slam/rerun_log.py).
rerun:
  timeline: time             # name of the one timeline: seconds since the first frame, s
  image_every_n_frames: 1    # colour, depth and boxes logged every N-th frame, frames
  jpeg_quality: 85           # colour images logged as JPEG of this quality, percent
  trajectory_every_n_frames: 10  # the camera path line is re-logged every N-th frame, frames
  map_every_n_keyframes: 10  # the live semantic map logged every N-th labelled keyframe and after loops, keyframes

# Per-frame input checks (slam/input_checks.py): report.json "input_checks"; duplicate and
# out-of-order stamps are skipped. Measured on every stride_px-th pixel.
input_checks:
  enabled: true              # check every frame (false: no frame is skipped or reported), -
  stride_px: 4               # measure every N-th pixel of every N-th row and column, px
  history_frames: 15         # running medians over this many recent healthy frames, frames
  min_history_frames: 5      # relative checks (stamp_gap, depth_holes, relative blur) wait for this many healthy frames, frames
  stamp_tolerance_s: 0.0001  # stamps this close to the previous frame's are duplicates (frame skipped), s
  gap_factor: 1.8            # stamp_gap: time since the previous frame over this x the median frame interval, ratio
  black_max_grey: 8.0        # black: colour mean grey below this, grey levels
  saturated_min_grey: 250.0  # saturated: a pixel's grey at or above this is saturated, grey levels
  saturated_fraction: 0.8    # saturated: more than this fraction of pixels saturated, fraction
  no_depth_max_fraction: 0.01  # no_depth: valid depth on fewer than this fraction of pixels, fraction
  depth_holes_ratio: 0.8     # depth_holes: valid depth fraction under this x the running median, ratio
  noise_max_fraction: 0.005  # noise: more than this fraction of pixels isolated pure black or white, fraction
  noise_neighbour_grey: 60.0  # noise: an isolated pixel differs from its right and lower neighbours by more than this, grey levels
  blur_ratio: 0.45           # blur: mean 1-px grey difference along rows or along columns under this x its running median, ratio
  relearn_after_frames: 150  # a running median that has flagged this many frames in a row starts again from the current frames (a lasting scene change; 0 = never), frames
  desync_max_lag_frames: 5   # desync: lags tried between depth and colour, -N..N, frames
  desync_depth_step_m: 0.1   # desync: a depth edge is a jump over this between neighbouring subsampled pixels, both with depth, m
  desync_depth_step_fraction: 0.05  # desync: a depth edge also jumps over this fraction of the nearer depth, fraction
  desync_min_edge_px: 20     # desync: a frame with fewer depth-edge subsampled pixels is not scored, px
  desync_min_spread: 1.3     # desync: frames whose best lag scores under this x their worst are uninformative (camera barely moving), ratio
  desync_lag_ratio: 1.5      # desync: a frame votes for its best non-zero lag when that lag scores at least this x lag 0, ratio
  desync_min_peak: 1.6       # desync: only judged while the median over recent frames of best lag score / median lag score is at least this (depth registered to colour), ratio
  desync_window_frames: 15   # desync: a frame is flagged when the median vote of this many recent informative frames is its lag (within 1), frames
  desync_registration_frames: 60  # desync: the registration median (desync_min_peak) is over this many recent informative frames, frames
