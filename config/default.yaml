# The defaults of every configuration key, with units: GENERATED from the models in
# slam/config.py (`slam config-defaults > config/default.yaml`); edit those, not this file.
# A file given with --config (or in $SLAM_CONFIG) overrides any subset of these keys.

# ==== A run's configuration (SlamConfig) ====

# How sequences are read.
source:
  rgb_topic: null  # colour topic override (bags)
  depth_topic: null  # depth topic override (bags)
  info_topic: null  # CameraInfo topic override (bags)
  sync_tolerance_s: 0.02  # colour/depth pairing tolerance, s
  frames: null  # frames "A:B" of the sequence (a quoted string in YAML), Python slice rules (A included, B not; either may be empty or negative); stamps unchanged; null = all
  max_frames: null  # read at most this many frames (after `frames`)
  tum_depth_scale: 5000.0  # TUM depth PNG value per metre
  sevenscenes_fps: 30.0  # 7-Scenes frame rate, Hz
  sevenscenes_depth_focal_px: null  # 7-Scenes: the depth camera's focal length (fx = fy, camera-intrinsics.txt's principal point), px; null = camera-intrinsics.txt's K as it is
  sevenscenes_colour_focal_px: null  # 7-Scenes: the colour camera's focal length (fx = fy, the depth camera's principal point, zero baseline), px; null = the depth camera's (features.colour_focal_scale then applies)
  prefetch_frames: 4  # frames decoded, and their ORB features extracted, ahead by a background thread (0 = in the main loop), frames

camera: null  # fallback intrinsics

# The depth camera's noise model, one for the whole run: sigma(z) = base + quadratic * z^2.
# The odometry's 3D residuals and depth-agreement checks, the bundle adjustment's depth factors
# and the object landmarks' centroids all use it.
depth_noise:
  base_m: 0.002  # depth sigma at zero range, m
  quadratic_per_m: 0.0025  # depth sigma growth with the square of the depth, 1/m

# ORB features on the colour image, lifted to 3D with the depth map (frontend.features).
features:
  max_features: 1000  # ORB keypoints per frame, count
  scale_factor: 1.2  # ORB pyramid scale between levels, ratio
  pyramid_levels: 8  # ORB pyramid levels, count
  fast_threshold: 20  # FAST corner threshold, grey levels
  image_scale: 1.0  # detect on the grey image resized by this factor, ratio
  min_depth_m: 0.3  # depth below this is no depth, m
  max_depth_m: 4.5  # depth beyond this is no depth, m
  depth_window_px: 2  # half-size of the depth window checked around a keypoint, px
  max_depth_spread: 0.04  # no depth where the window's (max-min)/depth exceeds this (edges), ratio
  opencv_threads: 2  # cv2.setNumThreads for the run (features, matching, optical flow; 0 = OpenCV default), count
  colour_focal_scale: 1.0  # colour camera focal length / the source's (depth) intrinsics; 1 = registered images, ratio

# Frame-to-keyframe visual odometry with a KISS-ICP depth fallback (frontend.odometry, frontend.icp).
odometry:
  match_ratio: 0.85  # Lowe ratio between best and second match, ratio
  max_hamming_bits: 64  # largest descriptor distance of a match, bits
  prior_gate_px: 50.0  # drop matches farther than this from the motion prior's prediction, px
  ransac_reprojection_px: 3.0  # PnP RANSAC inlier threshold, px
  ransac_iterations: 100  # PnP RANSAC iterations, count
  ransac_confidence: 0.99  # PnP RANSAC confidence, probability
  refine_iterations: 8  # Gauss-Newton refinement iterations, count
  huber_px: 2.0  # Huber threshold of the refinement, px
  min_inliers: 20  # fewest PnP inliers for a tracked frame, count
  symmetric_refinement: true  # average the PnP pose with the reverse refinement (frame depth -> keyframe pixels)
  depth_residual: auto  # add 3D point-to-point residuals (both frames' depth) to the PnP refinement; auto: when the source's depth is registered to colour (not 7-Scenes; a bag whose depth topic says registered/aligned)
  guided_radius_px: 0.0  # after PnP, the keyframe's 3D points are projected with the pose and matched within this radius (x pyramid scale), the pose refined on them (ATE: default synthetic 1.08 -> 0.87 cm, but seed-1 house 1.52 -> 1.71, 7-Scenes 4.51 -> 4.65; odometry 2x slower); 0 = off, px
  depth_max_median_sigma: 2.0  # 3D residuals enter only when both depths agree at the pixels' pose: median residual at most this, sigmas
  depth_max_pose_chi2: 50.0  # 3D residuals also enter only when the pose they give lies within this squared Mahalanobis distance of the pixels-only pose, under its covariance (the symmetric refinement's reverse pose likewise against the forward one, under its own): depth of another instant moves it far beyond what the pixels allow (seed-1 house: 430 at the first frame of desync:2 from frame 180, 98 and 93 at the first two of desync:1 from frame 180, where the pose with depth is 5 cm off and the pixels' 2 cm; tracked clean frames of the two test houses at most 26 and 15, the reverse pose at most 9), chi2 with 6 dof
  min_sigma_rot_rad: 0.002  # floor of an odometry edge's rotation sigma, rad
  min_sigma_trans_m: 0.003  # floor of an odometry edge's translation sigma, m
  sigma_scale: 9.0  # factor on the PnP covariance sigmas (correlated errors, depth/colour misalignment), ratio
  icp_fallback: true  # use KISS-ICP on the depth cloud when features fail
  icp_stride_px: 4  # depth image subsampling for the ICP cloud, px
  icp_min_range_m: 0.3  # KISS-ICP data.min_range, m
  icp_max_range_m: 5.0  # KISS-ICP data.max_range, m
  icp_voxel_size_m: 0.05  # KISS-ICP mapping.voxel_size, m
  icp_max_points_per_voxel: 20  # KISS-ICP mapping.max_points_per_voxel, count
  icp_initial_threshold_m: 0.1  # KISS-ICP adaptive_threshold.initial_threshold, m
  icp_min_motion_m: 0.01  # KISS-ICP adaptive_threshold.min_motion_th, m
  icp_max_iterations: 50  # KISS-ICP registration.max_num_iterations, count
  icp_min_points: 500  # fewest valid depth points for ICP, count
  icp_max_correction_m: 0.15  # reject an ICP pose farther than this from the prior, m
  icp_max_correction_deg: 10.0  # reject an ICP pose rotated more than this from the prior, deg
  icp_degenerate_ratio: 0.01  # an ICP translation direction whose normal-scatter eigenvalue is below this fraction of the largest keeps the motion prior's translation (a view of one wall lets ICP slide along it; 0 = off), ratio
  icp_sigma_rot_rad: 0.02  # rotation sigma of an ICP odometry edge, rad
  icp_sigma_trans_m: 0.03  # translation sigma of an ICP odometry edge, m
  fallback_fitness_distance_m: 0.05  # fallback check: a frame depth point within this of the keyframe's cloud fits, m
  check_inlier_fraction: 0.25  # a PnP pose against the keyframe with fewer inliers than this fraction of the keyframe's first tracked frame's is checked as a fallback pose is (a few matches near the prediction can fit a wrong pose after a kidnap; 0 = never), fraction
  fallback_min_fitness: 0.4  # fallback check: fewest frame depth points that fit the keyframe's cloud at the fallback pose (ICP, or PnP after a promotion), fraction
  fallback_min_overlap: 0.3  # fallback check: fewest keyframe pixels that land in the frame at the fallback pose (ICP, or PnP after a promotion), fraction
  fallback_min_ncc: 0.5  # fallback check: lowest grey-value correlation between keyframe and frame at the fallback pose, -1..1
  fallback_min_depth_previous: 0.6  # fallback check: fewest of the previous frame's depth pixels that the frame repeats at the relative pose the fallback pose implies (the true pose 0.76-1.0, a kidnap's look-alike poses that pass the keyframe checks 0.27-0.73: benchmarks/fallback_checks.py), fraction
  fallback_previous_depth_tolerance_m: 0.03  # ... a pixel's depth is repeated within this (times the range beyond 1 m), m
  fallback_min_gradient: 2.0  # fallback check: only keyframe pixels with at least this grey gradient (shrunk image) enter the correlation, grey levels/px
  fallback_min_textured_px: 100  # fallback check: fewer textured pixels than this in the frame and the correlation abstains (geometry decides), count
  fallback_image_scale: 0.25  # fallback check: images shrunk by this for the photometric check, factor
  max_jump_m: 0.3  # a tracked pose farther than this from the motion prior is a jump: the frame is lost, m
  max_jump_deg: 30.0  # a tracked pose turned more than this from the motion prior is a jump: the frame is lost, deg

# When the tracked frame becomes a keyframe (frontend.keyframes).
keyframes:
  max_translation_m: 0.25  # new keyframe after this much motion from the keyframe, m
  max_rotation_deg: 15.0  # new keyframe after this much rotation from the keyframe, deg
  min_inliers: 50  # new keyframe when PnP inliers against the keyframe fall below this, count
  min_inlier_fraction: 0.55  # new keyframe when inliers fall below this fraction of the first tracked frame's, ratio
  max_frames: 150  # new keyframe after this many frames at the latest, count
  min_frames: 2  # no new keyframe sooner than this many frames after the last (unless tracking degrades), count
  reuse: false  # on a revisit, track against an earlier keyframe that covers the view instead of making a new one (frontend.reuse): the map stops growing where it is complete
  reuse_max_distance_m: 0.3  # an earlier keyframe is a reuse candidate when its graph pose is this close to the frame's, m
  reuse_max_rotation_deg: 20.0  # ... and its optical axis within this angle of the frame's, deg
  reuse_candidates: 2  # nearest candidates tried (PnP from the predicted pose) per keyframe decision, count
  reuse_min_inliers: 80  # fewest PnP inliers against the earlier keyframe, count
  reuse_min_inlier_fraction: 0.3  # ... and at least this fraction of the inliers the current keyframe had with its first tracked frame, ratio
  reuse_refresh_keyframes: 50  # the candidate search re-reads every keyframe's pose from the graph after this many new keyframes (and after every accepted loop), count

# Bag-of-words loop detection and geometric verification (frontend.vocabulary, frontend.bow, frontend.loops).
loops:
  enabled: true  # detect loops at all
  word_radius_bits: 48  # a descriptor joins the nearest word within this distance, else founds a new word, bits
  bow_features: 400  # strongest keypoints of a keyframe that enter its bag of words, count
  vocabulary_index_min_words: 65536  # from this many vocabulary words on, the nearest word is searched in a FAISS binary HNSW index instead of exhaustively (0: always the index), count
  vocabulary_hnsw_neighbours: 16  # HNSW graph links per word (FAISS M), count
  vocabulary_hnsw_ef_search: 64  # HNSW search beam width (FAISS efSearch): larger finds the nearest word more often, slower, count
  vocabulary_hnsw_ef_construction: 40  # HNSW construction beam width (FAISS efConstruction), count
  exclude_recent_s: 10.0  # no candidates from the last this many seconds of the trajectory, s
  normalization_keyframes: 3  # normalise scores by the best score against this many most recent keyframes, count
  min_reference_score: 0.01  # skip the query when its score against recent keyframes is below this, score
  min_normalized_score: 0.15  # least BoW score / recent-keyframe score of a candidate, ratio
  min_common_words: 0.03  # least shared words of a candidate, fraction of the query's words
  island_keyframes: 3  # candidates within this many keyframe ids form one island, count
  temporal_consistency: 2  # consecutive queries whose islands agree before a candidate is verified, count
  max_islands: 3  # best islands followed and verified per query, count
  max_verifications: 3  # keyframes of an island verified per query (until one passes), count
  expand_neighbours: 2  # after a loop q -> m, the next keyframe whose own candidates close none is verified against m's neighbours (this many each side; 0 = off), count
  expand_backward: true  # after a loop q -> m, the keyframe before q, when it closed none, is verified against m's neighbours too, matched by projection from the pose the loop gives it (guided_radius_px)
  guided_radius_px: 12.0  # backward expansion: a match by projection lies within this of the predicted pixel (x pyramid scale), px
  guided_max_hamming_bits: 96  # backward expansion: largest descriptor distance of a match by projection (its position does most of the matching), bits
  verify_previous_query: true  # when an island becomes temporally consistent, also verify the previous query's island for the previous keyframe (else a revisit's first keyframe is never a loop)
  match_ratio: 0.85  # Lowe ratio of the verification matches, ratio
  max_hamming_bits: 64  # largest descriptor distance of a verification match, bits
  ransac_reprojection_px: 4.0  # verification PnP RANSAC inlier threshold, px
  ransac_iterations: 500  # verification PnP RANSAC iterations, count
  rigid_ransac_iterations: 200  # 3D-3D RANSAC iterations that seed the verification PnP, count
  depth_agreement_ratio: 0.05  # matched 3D points of the two keyframes agree when this close, fraction of their depth, ratio
  min_depth_agreement: 0.6  # least fraction of the loop's inliers (with depth in both) whose 3D points agree, ratio
  depth_residual: true  # where the source's depth is registered to colour, a verified loop's (and relocalisation's) pose is refined on the query's own depth too (3D residuals, as odometry.depth_residual) where both keyframes' depth is trusted: from pixels alone it trades rotation for translation on far surfaces (seed-1 house: loop poses 1-13 cm off against one wall 3.2 m away)
  min_inliers: 40  # fewest PnP inliers of a verified loop, count
  min_inlier_fraction: 0.25  # fewest inliers / matches of a verified loop, ratio
  max_translation_m: 0.75  # reject a loop whose relative pose moves more than this (a revisit is within 0.75 m, as the loop evaluation counts it), m
  max_rotation_deg: 45.0  # reject a loop whose relative pose turns more than this (a revisit is within 45 deg, as the loop evaluation counts it), deg
  wide_rotation_deg: 35.0  # a loop turning more than this must show an accurate pose (ORB is not affine invariant; such poses can err by 3-6 deg): wide_depth_agreement_ratio, deg
  wide_depth_agreement_ratio: 0.015  # ... its inliers' 3D points must agree this closely (fraction of depth; min_depth_agreement of them), ratio
  min_sigma_rot_rad: 0.01  # floor of a loop's rotation sigma, rad
  min_sigma_trans_m: 0.02  # floor of a loop's translation sigma, m
  sigma_scale: 9.0  # factor on the loop PnP covariance sigmas, ratio
  full_covariance: true  # a loop factor keeps its PnP covariance whole (scaled by sigma_scale^2, the floors' squares added on the diagonal): a loop seen against one far wall trades rotation for translation, and independent sigmas would hold it firmly in the direction it cannot tell (seed-1 house: loop poses 2-13 cm off, correlated); false: the diagonal's sigmas, floored

# Tracking loss (frontend.odometry, frontend.loops.relocalise, slam.tracking_loss): while lost every
# frame is tried against the keyframe database; after `timeout_s` a new map segment starts.
relocalisation:
  enabled: true  # try lost frames against the keyframe database (else a lost run of frames always ends in a new map segment)
  timeout_s: 2.0  # lost for this long without relocalising: a new map segment starts at the next frame with enough features, s
  min_features: 40  # fewest keypoints with depth of a lost frame that is tried or starts a segment, count
  max_candidates: 3  # best bag-of-words candidates verified per lost frame, count
  min_common_words: 0.05  # least shared words of a relocalisation candidate, fraction of the frame's words
  max_speed_m_s: 1.0  # a relocalised pose, or a merged segment's start, lies at most max_speed x time lost + prior_margin_m from the last pose before the loss (a look-alike room elsewhere fails this; 0 = no bound, for real kidnaps), m/s
  prior_margin_m: 0.5  # the distance added to that bound, m
  merge_neighbours: 2  # a loop between two map segments is confirmed by verifying its keyframes' neighbours (this many on each side) against each other, count
  merge_seam_links: 6  # after two segments merge, keyframe pairs of the two that the merged poses put within loops.max_translation_m and max_rotation_deg are verified (nearest first, matched by projection) until this many more loops tie them, each keyframe in one at most (0 = off), count
  confirm_neighbours: 2  # a relocalisation counts only when the lost frame also verifies, matched by projection from the pose it implies, against one of the matched keyframe's neighbours (this many on each side; 0 = off): a look-alike patch verifies against one keyframe, seldom against the views beside it, count
  confirm_max_m: 0.25  # that neighbour's verified pose of the frame agrees with the implied one within this (a right relocalisation from one keyframe can be 12 cm off where its neighbours' 80-215 inliers agree; a look-alike's neighbours fail their depth check), m
  confirm_max_deg: 10.0  # ... and within this, deg

# `slam localize --map` (slam/localize/): tracking a sequence against a saved map without
# changing it. Global relocalisation is the loop detector's (bag-of-words + PnP +
# the loop verification, `relocalisation.max_candidates` / `min_common_words` / `min_features`);
# every map pose comes through `loops`' verification gates. The `landmark_*` keys are
# `slam localize --landmarks`' (from a landmarks.json alone, docs/localisation.md).
localize:
  map_every_frames: 4  # while the odometry tracks, a frame is verified against the map every this many frames (those between are posed by odometry from the last map pose), frames
  map_retry_frames: 8  # after a frame no map keyframe verified, the next map verification (and global relocalisation) waits this many frames, frames
  global_retry_s: 1.0  # while the odometry carries the pose outside the map, global relocalisation is tried at most once per this long (a local map verification every map_retry_frames), s
  max_relocalisation_jump_m: 0.5  # a global relocalisation while the odometry carries a map pose counts only within this distance of it (else it is a new proposal to confirm), m
  anchor_window: 10  # an odometry chain's place in the map is the mean of its last this many map verifications (1 = the last alone), count
  map_candidates: 2  # nearest map keyframes a localised frame is verified against, by projection from its predicted pose, until one passes, count
  local_map_keyframes: 4  # a localised frame is first registered to the points of this many nearest map keyframes together (a local map; 1 = off), then to single keyframes, count
  map_radius_m: 1.5  # a map keyframe is a candidate when its position lies this close to the predicted camera position, m
  map_max_angle_deg: 60.0  # ... and its optical axis within this angle of the predicted one, deg
  confirm: true  # a global relocalisation counts only once the next frame, predicted from it by the odometry, verifies against the map too (else the first verification counts)
  max_odometry_s: 10.0  # frames are posed by odometry alone from the last map pose for at most this long, then unlocalised until the map is found again (0 = never by odometry alone), s
  landmark_seconds: 3.0  # --landmarks: the local landmarks come from a run over the source's first this many seconds, s
  landmark_min_observations: 2  # --landmarks: the local run keeps landmarks seen by this many of its keyframes (its landmarks.min_observations: 3 s make few keyframes), keyframes
  landmark_match_radius_m: 0.4  # --landmarks: a local landmark matches a same-class map landmark whose centroid lies this close to its placed centroid, m
  landmark_pair_tolerance_m: 0.3  # --landmarks: a pair (or triplet) of map landmarks seeds a hypothesis when its separations agree with the local ones within this, m
  landmark_min_baseline_m: 0.3  # --landmarks: a local pair seeds hypotheses only when this far apart across up (else its yaw is ill-defined), m
  landmark_sigma_floor_m: 0.1  # --landmarks: added (squared) to each centroid's covariance in the fit: partial views shift a centroid more than its covariance says, m
  landmark_use_up: true  # --landmarks: with an up vector in both landmarks files, hypotheses are 2 points + up and the fit keeps the up vectors aligned (else triplets, 6 DoF)
  landmark_up_sigma_deg: 3.0  # --landmarks: sigma of the prior that the two files' up vectors agree, deg
  landmark_min_matches: 3  # --landmarks: fewest matched landmarks of a localisation, count
  landmark_min_matched_fraction: 0.6  # --landmarks: a localisation matches at least this fraction of the local landmarks (a right placement explains most of what the robot saw), ratio
  landmark_max_rms_m: 0.2  # --landmarks: largest RMS centroid residual of a localisation, m
  landmark_min_margin: 1  # --landmarks: the best placement must match this many landmarks more than the second best distinct one, count
  landmark_max_missing: 0  # --landmarks: most map landmarks the placement puts where the local depth sees free space (unmatched), count
  landmark_free_margin_m: 0.3  # --landmarks: a point of a placed map landmark's box is seen through when the depth there lies this much beyond it (met within it), m
  landmark_free_fraction: 0.8  # --landmarks: a keyframe sees free space at a landmark when this fraction of its box points that tell are seen through, ratio
  landmark_free_min_views: 2  # --landmarks: a landmark is missing when this many keyframes (and more than half of those that tell) see free space at it, keyframes
  landmark_max_hypotheses: 20000  # --landmarks: most hypotheses scored (a seeded random subset above), count
  landmark_refine_modes: 5  # --landmarks: best-scoring distinct placements refined and compared, count
  landmark_distinct_m: 0.5  # --landmarks: two placements are distinct when they put the local landmarks' centre this far apart ..., m
  landmark_distinct_deg: 20.0  # --landmarks: ... or turn this far apart, deg
  landmark_max_log10_nfa: 0.0  # --landmarks: largest log10 of the expected number of placements as good by chance (a contrario, docs/localisation.md), -

# Extra pose-graph edges from each new keyframe to earlier non-consecutive keyframes it overlaps (frontend.covisibility).
covisibility:
  enabled: true  # add covisibility edges at all
  window_keyframes: 4  # earlier keyframes (before the odometry predecessor) tried for each new keyframe, count
  match_ratio: 0.85  # Lowe ratio of the matches, ratio
  max_hamming_bits: 64  # largest descriptor distance of a match, bits
  prior_gate_px: 30.0  # drop matches farther than this from the graph's predicted pose, px
  ransac_reprojection_px: 3.0  # PnP RANSAC inlier threshold, px
  ransac_iterations: 100  # PnP RANSAC iterations, count
  refine_iterations: 8  # Gauss-Newton refinement iterations, count
  huber_px: 2.0  # Huber threshold of the refinement, px
  min_inliers: 60  # fewest PnP inliers of an edge, count
  max_correction_m: 0.08  # drop an edge whose pose is farther than this from the graph's, m
  max_correction_deg: 4.0  # drop an edge whose pose turns more than this from the graph's, deg
  sigma_scale: 9.0  # factor on the PnP covariance sigmas, ratio
  min_sigma_rot_rad: 0.002  # floor of an edge's rotation sigma, rad
  min_sigma_trans_m: 0.003  # floor of an edge's translation sigma, m

# Dense refinement (frontend.dense): Open3D's hybrid photometric + depth RGB-D odometry on
# an image pyramid, from the sparse estimate, for keyframe edges and optionally every frame.
dense:
  enabled: true  # align each new keyframe densely with its recent predecessors
  unregistered_depth: false  # align also where depth is not registered to colour (7-Scenes: the hybrid term then follows the depth camera, 1.10 -> 3.86 cm against the colour SfM reference)
  neighbours: 2  # last keyframes kept and aligned with each new keyframe (the odometry predecessor; each older one adds an edge), count
  refine_frames: true  # also align every tracked frame with its keyframe (frame_method; the output trajectory's frame poses, not the tracking)
  scale: 0.5  # image scale of the alignment (0.5: 320x240 from 640x480), ratio
  iterations_per_level: [5, 3, 3]  # keyframe alignment: Gauss-Newton iterations per pyramid level, coarsest first (its length: the levels), count
  frame_iterations_per_level: [3]  # open3d frame alignment and the convergence check: iterations per pyramid level, coarsest first, count
  frame_method: direct  # refine_frames' alignment: direct (frontend/direct.py: the keyframe's strongest-gradient pixels, photometric + depth residuals, a few ms) or open3d (every pixel, about 100 ms), -
  direct_iterations_per_level: [3, 3]  # direct frame alignment: Gauss-Newton iterations per pyramid level, coarsest first (its length: the levels, each half the next), count
  direct_points: 10000  # direct frame alignment: keyframe pixels used per level (strongest intensity gradient, with depth), count
  direct_intensity_sigma: 0.02  # direct frame alignment: sigma of the photometric residual (grey in [0, 1]), -
  direct_huber: 2.0  # direct frame alignment: Huber kernel width, sigmas
  max_depth_spread_m: 0.05  # a downsampled depth pixel is dropped when its source pixels' depths spread (std) more than this (a depth edge), m
  depth_diff_max_m: 0.03  # largest depth difference of a correspondence, m
  min_depth_m: 0.3  # depth below this is ignored, m
  max_depth_m: 4.0  # depth beyond this is ignored, m
  min_correspondence_fraction: 0.2  # refuse an alignment with fewer pixels in correspondence, fraction of the image
  max_correction_m: 0.08  # refuse an alignment moving the sparse estimate farther than this, m
  max_correction_deg: 3.0  # refuse an alignment turning the sparse estimate more than this, deg
  correction_sigmas: 2.0  # an alignment started from a sparse estimate with sigmas (a keyframe's odometry edge, a tracked frame: the PnP covariance x odometry.sigma_scale) is believed when its correction lies within this many of them (Mahalanobis distance over the 6 axes; frontend/alignment_gate.py), instead of max_correction_m / _deg; 0 = the fixed bounds, sigmas
  correction_sigmas_max_m: 0.2  # ... and moves it at most this far, m
  convergence_check: false  # run one more pass after each keyframe alignment and refuse it when that still moves it (max_final_step_m/deg); about 130 ms of CPU more per keyframe
  max_final_step_m: 0.002  # refuse a keyframe alignment that one more pass moves farther than this (not converged), and a direct frame alignment whose last step does, m
  max_final_step_deg: 0.05  # refuse a keyframe alignment that one more pass turns more than this (not converged), and a direct frame alignment whose last step does, deg
  point_sigma_m: 0.01  # per-pixel sigma scaling Open3D's information matrix into edge sigmas, m
  min_sigma_rot_rad: 0.0005  # floor of a dense edge's rotation sigma, rad
  min_sigma_trans_m: 0.001  # floor of a dense edge's translation sigma, m
  refine_loops: true  # also align each verified loop's two keyframes densely, from the loop's PnP pose (every keyframe's scaled grey and depth in mm are kept for it as PNG, about 0.09 MB each at scale 0.5): a believed alignment replaces the loop's relative pose for the graph's gate (PnP covariance kept) and enters as a dense edge once the loop is accepted (seed-1 house with kidnap:30@240: loop poses 0.9-8 cm off by PnP, 0.01-0.13 cm dense; ATE 0.40 -> 0.08 cm)
  loop_max_correction_m: 0.15  # refuse a loop alignment moving the loop's PnP pose farther than this (PnP loop poses against one far wall err by up to 13 cm), m
  loop_max_correction_deg: 3.0  # refuse a loop alignment turning the loop's PnP pose more than this, deg
  loop_sigma_scale: 2.0  # a refined loop's dense edge: factor on the alignment's sigmas (those of a keyframe edge, from Open3D's information matrix and floored), ratio

# The final bundle adjustment: keyframe poses and the world points of ORB tracks across
# keyframes, jointly with the pose graph (frontend.tracks, backend.graph).
bundle:
  enabled: true  # bundle-adjust keyframes and point tracks once at the end of a run
  max_keyframes: 3000  # skip it for a graph of more keyframes (its cost grows with the map: long runs without map reuse), count
  match_ratio: 0.85  # Lowe ratio of the matches between keyframes, ratio
  max_hamming_bits: 64  # largest descriptor distance of a match, bits
  gate_px: 1.0  # a match agrees with the graph when its 3D point reprojects this close (x pyramid scale), px
  min_observations: 2  # fewest keyframes seeing a track, count
  pixel_sigma_px: 1.0  # keypoint sigma at the finest pyramid level (x scale), px
  huber_px: 2.0  # Huber threshold of the reprojection factors, sigmas
  unregistered_depth_sigma_scale: 3.0  # depth sigmas times this where depth is not registered to colour (7-Scenes: depth read at the colour pixel is off at edges), ratio
  max_iterations: 30  # Levenberg-Marquardt iterations of each pass, count
  outlier_probability: 0.95  # after a pass, observations over this chi-square quantile (2 or 3 dof) are dropped, probability
  outlier_passes: 0  # passes followed by outlier removal before the last one (the 1 px gate leaves almost none: 1 of 20,579 on 7-Scenes), count

# The GTSAM pose graph (backend/graph.py): prior, loop noise model, consistency gate, iSAM2.
backend:
  prior_rotation_sigma_rad: 1.0e-06  # prior on the first keyframe, rotation 1-sigma, rad
  prior_translation_sigma_m: 1.0e-06  # prior on the first keyframe, translation 1-sigma, m
  loop_robust_kernel: cauchy  # robust M-estimator on loop factors (none = Gaussian), -
  loop_robust_width: 1.0  # robust kernel parameter, in whitened units (sigmas), -
  loop_gate_probability: 0.999  # consistency gate: chi-square (6 dof) quantile a loop's innovation, its residual after optimisation and 2x the graph-error increase must stay under, -
  loop_check_max_iterations: 50  # Levenberg-Marquardt iterations of the trial optimisation, -
  loop_update_iterations: 2  # iSAM2 update iterations after an accepted loop, -
  relinearize_threshold: 0.05  # iSAM2 relinearisation threshold on the tangent delta (the run ends with one batch optimisation, backend.final_optimisation, which the outputs come from), rad or m
  relinearize_skip: 1  # iSAM2 relinearises every N updates, -
  final_optimisation: true  # at the end of a run, one batch Levenberg-Marquardt optimisation of the whole graph before the outputs are written
  landmark_robust_kernel: cauchy  # robust M-estimator on landmark observation factors (none = Gaussian), -
  landmark_robust_width: 1.345  # landmark robust kernel parameter, in whitened units (sigmas), -
  landmark_min_sigma_m: 2.0  # floor on each axis of a landmark observation's 1-sigma in the graph (the centroid of the visible surface moves with the view; at 0.3 m the SSD's one-sided furniture boxes pulled the seed-1 house's ATE from 1.5 to 2.3 cm), m
  landmark_merge_sigma_m: 0.001  # two merged landmarks are tied by a zero Point3 difference with this 1-sigma, m
  merge_agreement_m: 0.1  # two loops between map segments confirm a merge when their alignments agree this well at the keyframe, m
  merge_agreement_deg: 5.0  # two loops between map segments confirm a merge when their alignments agree this well in rotation, deg

# Detectors, box tracking (thesis §4.2), per-point class distributions (§4.3) — semantics/.
semantics:
  detector: none  # detector: none | onnx:MODEL.onnx | file:DETECTIONS.json, -
  classes: [chair, table, sofa, bed, monitor, cup, bottle, laptop, plant, book, keyboard, microwave, oven, sink, refrigerator, toilet, clock, vase]  # the project's object classes (background is implicit, after the last), -
  class_map: coco_classes.yaml  # COCO name -> project class map for onnx detectors (path, or a file in config/), -
  # When the detector runs and which of its boxes are kept (every detector).
  detection:
    score_threshold: 0.3  # detections below this score are dropped, -
    nms_iou: 0.45  # per-class NMS: boxes overlapping more than this IoU are removed, -
    file_stamp_tolerance_s: 0.02  # file detector: a frame gets the boxes of the nearest stamp within this, s
    every_n_frames: 5  # run the detector every N frames (and on keyframes); tracking in between, frames
  # YOLOX-style ONNX detectors (semantics/onnx_yolox.py).
  onnx:
    input_size_px: 416  # square network input of YOLOX-style ONNX models, px
    pad_value: 114  # letterbox padding value of the ONNX input, grey level 0-255
    threads: 1  # onnxruntime intra-op threads of the ONNX detector (1: the pipeline's other thread is busy with its own work), threads
  # Median-flow box tracking between detections (thesis §4.2, semantics/tracking.py).
  tracking:
    match_iou: 0.7  # a same-class detection above this IoU replaces a tracked box, -
    window_frames: 15  # moving average of tracked-box scores over this many frames (W), frames
    min_score: 0.05  # tracked boxes whose score falls below this are dropped, -
    grid_points: 10  # median flow: grid of N x N points inside each box, points per side
    lk_window_px: 11  # Lucas-Kanade window side, px
    lk_levels: 3  # Lucas-Kanade pyramid levels above the full image, levels
    fb_error_max_px: 2.0  # median flow: points with forward-backward error above this are dropped, px
    lk_error_max: 20.0  # median flow: points whose LK patch error (mean |grey difference|) exceeds this are dropped, grey levels 0-255
    max_residual_px: 10.0  # median flow fails when the median |displacement - median| exceeds this, px
    min_points: 4  # median flow fails with fewer surviving points than this, points
    min_box_px: 4.0  # tracked boxes narrower or lower than this (after clipping) are dropped, px
  # Per-point class distributions from the tracked boxes (thesis §4.3, semantics/labels.py) and the live map.
  labels:
    max_distance_m: 4.0  # depth beyond this gets no class distribution, m
    voxel_size_m: 0.05  # voxel size of keyframe points and of the fused map, m
    pixel_stride: 2  # back-project every N-th depth pixel in u and v before voxelising, px
    background_boost: 5.0  # points in no box (objects mode: in no object): background score raised by this fraction (the thesis' 0.10 needs about 50 such views to undo one box of score 0.9; 5.0 about 3: on three held-out houses with SSD-RGB and F-R-CNN-D point accuracy 87.2 -> 89.5 %, mean IoU 57.4 -> 59.8 %), -
    max_box_score: 0.7  # box scores are clipped to this in the class update, so no class reaches probability 0 and one view of a box outweighs about two views of the point outside every object (with background_boost 5), not four (0.99: 0.7 on three held-out houses with SSD-RGB and F-R-CNN-D point accuracy 89.45 -> 89.93 %, mean IoU 59.78 -> 60.92 %, landmarks unchanged), -
    mode: objects  # boxes: every point in a box gets its class likelihood (thesis §4.3); objects: only the box's object (the depth-consistent cluster semantics/landmarks.py segments, the landmarks' points) does, every other point the background boost, -
    reanchor_tolerance_m: 0.002  # live semantic map: after an optimisation, a keyframe whose pose moved (origin or the point 1 m in front) by more than this is re-fused at its new pose, the others are reused (the map written at the end is re-fused at the final poses exactly), m
  # The project's torch detectors, ssd and frcnn (semantics/ssd.py, semantics/frcnn.py).
  network:
    threads: 1  # ssd and frcnn detectors: torch.set_num_threads when it is built (0 = leave torch's default), threads
    ssd_top_k: 200  # ssd detector: candidates per class before NMS, boxes
    max_detections: 100  # ssd and frcnn detectors: detections per frame after NMS, boxes
    frcnn_proposals: 40  # frcnn detector: RPN proposals (after NMS at IoU 0.7) the box head scores per frame, boxes
  # Two SSD networks fused, `ssd:A,B` (thesis §4.1.2).
  fusion:
    level: detection  # ssd:A,B fusion: both networks' candidate boxes pooled into one NMS (detection) or weighted average per default box (decision), -
    decision_weight: 0.5  # decision-level fusion: weight of network A (B gets 1 - this) where no class weights are used, -
    decision_class_weights: auto  # decision-level fusion: per-class weights of network A (`slam learn-fusion`'s JSON): auto (A_STEM+B_STEM.fusion.json beside A's weights when present), none (decision_weight for every class), or a path, -

# Object landmarks (semantics/landmarks.py): segmenting tracked boxes into object
# observations, associating them across keyframes, their noise in the pose graph.
landmarks:
  session_min_expected_views: 3  # a prior session's landmark counts as gone from its place when this many keyframes of the new session had it in view and none observed it, count
  session_max_seen_fraction: 0.2  # ... and at most this fraction of those keyframes observed it, fraction
  session_max_move_m: 8.0  # a gone landmark has moved to a new-session landmark of its class first seen within this distance (the nearest), m
  session_min_visible_fraction: 0.5  # in view = at least this fraction of the landmark box's projected rectangle inside the image, the box in front of the camera, its centre within semantics.labels.max_distance_m, fraction
  session_split_max_inside: 0.2  # a prior session's landmark that the new session's observations joined is split in two at the session's end when at most this fraction of those observations' points lie inside the box of the prior ones (grown by box_margin_m): the object moved less than the association reaches (a lamp moved 0.5 m) and the prior part is tested as gone; 0: never split, fraction
  min_box_score: 0.3  # boxes whose (moving-average) score is below this make no object observation, -
  centre_fraction: 0.5  # the central part of a box (this fraction of its width and height) gives the object's reference depth, -
  nested_box_fraction: 1.0  # a box of another class with this fraction of its area inside a box is nested: its points are not the outer object's, -
  reference_depth_percentile: 15.0  # an object's reference depth: this percentile of the depths in its box's central part, %
  depth_band_factor: 0.75  # object points lie within this x the box's metric size (larger side at the reference depth) of the reference depth, -
  depth_band_min_m: 0.15  # ... but at least this far, m
  cluster_radius_m: 0.08  # object points closer than this are one connected cluster, m
  free_standing: labels  # the free-standing test (semantics/landmarks.py `_free_standing`: a box's clusters that do not continue past it are a free-standing object seen against what is behind it, the wall behind a floor lamp's pole): off; labels: for the objects the point labels use (semantics.labels.mode objects), landmark observations without it; all: for both (on three held-out houses with SSD-RGB and F-R-CNN-D, labels raised point accuracy 89.93 -> 90.25 % and mean IoU 60.92 -> 61.63 % with landmarks unchanged; all (with 0.3 / 0.5) gave 90.27 % and 61.60 % but landmark precision 90.5 -> 89.9 % and recall 90.4 -> 89.9 %: a floor lamp segmented without its base gives a box that no longer reaches the floor), -
  free_standing_max_leak: 0.5  # ... a cluster is contained in its box when at most this fraction of its points' count lies in a ring around the box (2 x cluster_radius_m wide at the reference depth, in the depth band) connected to it, fraction
  free_standing_min_iou: 0.4  # ... span the box: the image rectangle of their points overlaps the box by at least this IoU (0.5 / 0.4 chosen from 0.3-0.5 / 0.4-0.5 on the three held-out houses: mean IoU 61.55-61.63 %, all within 0.1), -
  free_standing_min_part: 0.25  # ... the contained clusters with at least this fraction of the largest contained one's points (a lamp's shade and pole, not a patch of wall beside a sofa), -
  min_points: 5  # object observations with fewer points are dropped, points
  same_object_overlap: 0.5  # two same-class boxes of one keyframe sharing this fraction of the smaller one's points are one object, -
  centroid_depth_sigma_extra_m: 0.003  # a centroid's depth sigma: the depth camera's (depth_noise) at the centroid's depth plus this (box and segmentation errors), m
  view_sigma_fraction: 0.15  # centroid noise from seeing only part of an object: this fraction of the observed extent, -
  view_sigma_min_m: 0.02  # ... but at least this, m
  gate_probability: 0.99  # association and duplicate merging: chi-square (3 dof) quantile of the centroid Mahalanobis distance, -
  max_association_distance_m: 1.0  # an observation never joins a landmark whose centroid is farther than this, m
  overlap_fraction: 0.5  # an observation (or landmark) with this fraction of its points inside a same-class landmark's box also joins it, -
  box_margin_m: 0.05  # landmark boxes are grown by this on every side for that test, m
  duplicate_surface_fraction: 0.5  # two same-class landmarks no keyframe saw together are also one when this fraction of the smaller one's map points lie within cluster_radius_m of the other's (one surface: a long sofa's two ends seen apart), -
  coincident_box_fraction: 0.8  # two same-class landmarks a keyframe saw together are still one when each one's box lies this much inside the other's (grown by box_margin_m): solid objects share no volume, so one object the detector split in a view (0.89 for the demo house's two such, at most 0.66 for distinct neighbours), fraction of the box volume
  other_class_box_iou: 0.45  # a confirmed landmark whose box overlaps a confirmed landmark of another class by this volume IoU (boxes grown by box_margin_m), the other with both more observations and a higher confidence, is one object the detector also named wrongly (a chair box over a desk) and is not confirmed; 0 = off (on the demo house and three held-out houses with SSD-RGB and F-R-CNN-D the pairs it left out, all false landmarks, had IoU 0.54-0.58 and 0.79; pairs of two true objects at most 0.35), -
  min_observations: 5  # landmarks seen by fewer keyframes are not confirmed (not exported; about 2 s of view at the synthetic walks' 2.4 keyframes/s: on three held-out houses with SSD-RGB and F-R-CNN-D, 3 gave precision 81.5 % and recall 92.7 %, 5 gives 90.5 % and 90.4 %), keyframes
  min_confidence: 0.4  # landmarks whose confidence (mean observation score x (1 - 0.5^observations)) is under this are not confirmed (not exported), ratio
  up_axis: z  # world up axis for the ground-plane oriented extent (none: 3D PCA), -
  extent_percentile: 1.0  # extents span the percentiles p .. 100-p of the points along each axis, %
  voxel_support_fraction: 0.3  # a landmark's extent uses the voxels included by at least this fraction of the best-supported voxel's observations, -
  box_support_fraction: 0.5  # a landmark's extent uses the voxels that at least this fraction of its extent observations whose image holds them have inside their box (the wall beside a picture that an oblique view's box catches; 0: off), -
  ground_from_map: true  # at the end of a run the up direction and the floor come from the map's horizontal surfaces (semantics/ground.py); extents then use that up, -
  ground_normal_radius_m: 0.15  # map point normals from the 16 nearest neighbours, when all are within this radius, m
  ground_cone_deg: [45.0, 30.0, 20.0, 10.0, 5.0]  # up: mean of the normals within each of these angles of the last estimate in turn, deg
  ground_min_points: 100  # fewer horizontal map points than this in a cone: the prior up stays, no floor, points
  ground_floor_fraction: 0.3  # floor: the lowest 2 cm height bin of horizontal points holding this fraction of the fullest bin's count, ratio
  ground_min_camera_height_m: 0.3  # the floor lies at least this far below every keyframe camera, m
  floor_classes: [chair, table, sofa, bed, dresser, night stand, garbage bin, refrigerator, toilet, oven]  # classes that stand on the floor and are lower than the camera: their boxes extend down to it (legs rarely give depth points; tall ones such as bookshelves and doors are left out, as their tops are often out of view), -
  floor_snap_max_m: 0.8  # a floor-class box extends to the floor when its bottom is at most this far above it (or below it), m
  floor_band_m: 0.05  # with a floor: a landmark's points at most this far above it are the floor in front of or under the object, not the object: left out of its extent, and a box that reached down into the band extends to the floor when its bottom is then within 2 x this of it (0: off), m
  reanchor_tolerance_m: 0.002  # re-anchoring recomputes a landmark when one of its keyframes (origin or the point 1 m in front) moved more than this, m
  extent_max_observations: 20  # a landmark's extent uses at most this many of its observations, spread over its history, observations
  map_voxel_size_m: 0.03  # a landmark's world points are voxelised at this size for its extent, m

# The semantics stage the pipeline calls (slam/semantic_stage.py): when the detector runs,
# the box tracker's image size, the landmarks' world up axis, keyframe thumbnails.
semantic_stage:
  detect_on_keyframes: true  # also run the detector on every frame that becomes a keyframe (besides every semantics.detection.every_n_frames), -
  track_image_scale: 1.0  # box tracking runs on the grey image resized by this factor (boxes scaled back), -
  stale_box_inside_fraction: 0.5  # on a keyframe, a tracked box the detector did not confirm that overlaps a confirmed box of its class by at least this fraction of the smaller box's area is a drifted copy of it and is left out of labels and objects, ratio
  up_axis_from_first_keyframe: true  # landmarks' up axis: the first keyframe camera's -y snapped to the nearest world axis (a run's world is its first camera's frame); false: landmarks.up_axis, -
  thumbnail_every_n_keyframes: 5  # keep a thumbnail with tracked boxes of every N-th keyframe for the report, keyframes
  max_thumbnails: 48  # thumbnails kept at most (beyond this every other one is dropped and N doubled), count

# The run report (slam/report_html.py: `report.html`) and `slam view` (slam/view.py).
report:
  dpi: 100  # resolution of the report's plots, dots per inch
  max_thumbnails: 12  # keyframe thumbnails shown in the report's strip, count
  thumbnail_width_px: 200  # width of a keyframe thumbnail, px
  max_map_points: 200000  # semantic map points drawn (evenly subsampled beyond this), count
  view_width_px: 1200  # width of the `slam view` image, px
  view_height_px: 900  # height of the `slam view` image, px

# `slam batch` (slam/batch/): many sequences as Ray tasks, one run each.
batch:
  cpus_per_run: 1.0  # Ray CPUs each run reserves (`--cpus-per-run`): a node of C CPUs runs at most C / this at once, which bounds the memory, CPUs
  max_retries: 3  # a run whose worker process dies is started again this many times (Ray max_retries), count
  stop_wait_s: 600.0  # after Ctrl-C, how long the running runs may take to write their partial outputs before the summary is written without them, s
  reuse_workers: true  # a Ray worker process runs one sequence after another (the imports paid once per worker; each run's peak memory is its own: the process's peak is reset at its start); false: a fresh process per sequence
  worker_niceness: 0  # niceness of the worker processes of the local Ray instance `slam batch` starts (Ray's own default, 15, lets any other process on the machine take the CPU first, which slows a batch run against a `slam run` beside it); a cluster joined with --address keeps its own (`RAY_worker_niceness` at `ray start`), nice value

# The rerun recording of `--rerun FILE.rrd` (slam/rerun_log.py).
rerun:
  timeline: time  # name of the one timeline, seconds since the first frame (s)
  image_every_n_frames: 1  # colour, depth and boxes logged every N-th frame, frames
  jpeg_quality: 85  # colour images are logged as JPEG of this quality, percent
  trajectory_every_n_frames: 10  # the camera path line is re-logged every N-th frame, frames
  map_every_n_keyframes: 10  # the live semantic map is logged every N-th labelled keyframe (and after every loop that moved it; the final map at the end), keyframes

# Per-frame input checks (slam/input_checks.py): stamps, black/saturated/noisy/blurred colour,
# missing depth; measured on a subsample, compared with fixed thresholds and running medians.
input_checks:
  enabled: true  # check every frame (false: no frame is skipped or reported), -
  stride_px: 4  # measure every N-th pixel of every N-th row and column, px
  history_frames: 15  # running medians over this many recent healthy frames, frames
  min_history_frames: 5  # relative checks (stamp_gap, depth_holes, relative blur) wait for this many healthy frames, frames
  stamp_tolerance_s: 0.0001  # stamps this close to the previous frame's are duplicates (frame skipped), s
  gap_factor: 1.8  # stamp_gap: time since the previous frame over this x the median frame interval, ratio
  black_max_grey: 8.0  # black: colour mean grey below this, grey levels
  saturated_min_grey: 250.0  # saturated: a pixel's grey at or above this is saturated, grey levels
  saturated_fraction: 0.8  # saturated: more than this fraction of pixels saturated, fraction
  no_depth_max_fraction: 0.01  # no_depth: valid depth on fewer than this fraction of pixels, fraction
  depth_holes_ratio: 0.8  # depth_holes: valid depth fraction under this x the running median, ratio
  noise_max_fraction: 0.005  # noise: more than this fraction of pixels isolated pure black or white, fraction
  noise_neighbour_grey: 60.0  # noise: an isolated pixel differs from its right and lower neighbours by more than this, grey levels
  blur_ratio: 0.45  # blur: mean 1-px grey difference along rows or along columns under this x its running median, ratio
  relearn_after_frames: 150  # a running median that has flagged this many frames in a row starts again from the current frames (a lasting scene change; 0 = never), frames
  desync_max_lag_frames: 5  # desync: lags tried between depth and colour, -N..N, frames
  desync_depth_step_m: 0.1  # desync: a depth edge is a jump over this between neighbouring subsampled pixels, both with depth, m
  desync_depth_step_fraction: 0.05  # desync: a depth edge also jumps over this fraction of the nearer depth, fraction
  desync_min_edge_px: 20  # desync: a frame with fewer depth-edge subsampled pixels is not scored, px
  desync_min_spread: 1.3  # desync: frames whose best lag scores under this x their worst are uninformative (camera barely moving), ratio
  desync_lag_ratio: 1.5  # desync: a frame votes for its best non-zero lag when that lag scores at least this x lag 0, ratio
  desync_min_peak: 1.6  # desync: only judged while the median over recent frames of best lag score / median lag score is at least this (depth registered to colour), ratio
  desync_window_frames: 15  # desync: a frame is flagged when the median vote of this many recent informative frames is its lag (within 1), frames
  desync_registration_frames: 60  # desync: the registration median (desync_min_peak) is over this many recent informative frames, frames
  desync_geometry: true  # desync: a frame whose lag is carried over frames without depth-edge evidence of their own keeps its own depth when the motion prior says it repeats the last tracked frame's depth better (slam/pipeline/resync.py)
  desync_geometry_margin: 0.1  # desync_geometry: ... by at least this much more of the last frame's depth pixels than the lagged depth, fraction
  desync_doubt_unseen: true  # desync: when a delay's start or end is first seen after frames without depth-edge evidence, the keyframes made since (it may have happened among them, unseen) lose their dense edges and are marked doubted; where the depth stream's jump places the change, those before it keep theirs and those after are given the depth the new lag names and aligned again (slam/pipeline/doubt.py; seed-1 house desync:2@180-240: ATE 3.50 -> 0.11 cm)
  desync_unseen_change_frames: 4  # desync_doubt_unseen: a delay's start or end is looked for over this many informative frames after frames without evidence (its first vote, or the episode's end at the second lag-0 best in a row, can take a few); their records are dropped after twice as many, frames
  desync_onset_drop: 0.03  # desync_doubt_unseen: the depth stream jumped (a delay began or ended) on the frame whose depth agrees with the last frame's this far under the median over the stretch (seed-1 house desync:2@180-240: 0.930 against 0.993-0.998), fraction
  desync_stash_keyframes: 16  # desync_doubt_unseen: keyframes of frames without evidence whose colour and candidate depths are kept for re-pairing (the newest; about 2 MB each at the dense scale), keyframes
  desync_resync: true  # desync: a frame whose own lag (slam/input_checks.py) puts its depth l > 0 frames ahead of its colour takes the depth delivered l frames earlier, trusted then (slam/pipeline/resync.py)

# ==== The tools' configuration (ToolsConfig) ====

# The synthetic world generator (`slam synth`, `slam demo`): house, camera path, renderer,
# Kinect-like depth model and the ground truth it derives.
synth:
  seed: 0  # random seed of house, textures, path and noise, -
  session: 1  # session of the same house (same objects, textures and world frame): 1 = the original walk; K >= 2 another camera path, lighting and sensor noise drawn from (seed, K), -
  moved: 0  # movable objects (chair, box, garbage bin, lamp, pillow) put on another free floor spot of their room in this session, listed in session.json, count
  removed: 0  # movable objects taken out of the house in this session, listed in session.json, count
  frames: 360  # frames to render, count
  rooms: 2  # rooms in a row, joined by corridors, count
  width_px: 640  # image width, px
  height_px: 480  # image height, px
  fx_px: 525.0  # focal length x (principal point at the image centre), px
  fy_px: 525.0  # focal length y, px
  fps_hz: 15.0  # frame rate, Hz
  start_stamp_s: 100.0  # stamp of the first frame, s
  speed_m_s: 0.35  # walking speed along the path, m/s
  camera_height_m: 1.3  # mean camera height above the floor, m
  height_amplitude_m: 0.06  # slow up/down motion of the camera, m
  pitch_deg: -10.0  # mean pitch (negative looks down), deg
  pitch_amplitude_deg: 3.0  # pitch oscillation amplitude, deg
  roll_amplitude_deg: 2.0  # roll oscillation amplitude, deg
  path_lobe_radius_m: 0.65  # radius of the two touching loops walked in each room, m
  path_clearance_m: 0.35  # furniture keeps this distance from the walked loops, m
  look_outward_deg: 35.0  # largest turn of the view from the walking direction towards the walls, deg
  bare_wall_s: 0.0  # look straight at a bare wall for this long in the first loop (0 = never), s
  identical_rooms: false  # furnish every room like the first: same size, furniture, layout, textures and posters (perceptual aliasing)
  path_smoothing_m: 0.1  # Gaussian smoothing of the path's corners (sigma along the path), m
  room_width_min_m: 5.2  # room size along the row of rooms, lower bound, m
  room_width_max_m: 6.2  # room size along the row of rooms, upper bound, m
  room_depth_min_m: 6.4  # room size across the row, lower bound, m
  room_depth_max_m: 7.0  # room size across the row, upper bound, m
  room_height_m: 2.6  # ceiling height, m
  corridor_length_m: 2.0  # corridor between two rooms, m
  corridor_width_m: 1.1  # corridor (and door opening) width, m
  texture_size_px: 256  # side of every procedural texture, texels
  ambient: 0.5  # ambient light, fraction of albedo
  key_light: 0.45  # Lambert weight of the moving key light, fraction of albedo
  fill_light: 0.15  # Lambert weight of the opposite fill light, fraction of albedo
  light_gain_amplitude: 0.15  # light intensity varies by +- this over the sequence, fraction
  light_period_s: 12.0  # period of the light intensity variation, s
  light_azimuth_rate_deg_s: 4.0  # the key light's direction turns at this rate, deg/s
  colour_noise_std: 1.0  # Gaussian sensor noise on colour, grey levels (0-255)
  depth_min_range_m: 0.4  # no depth closer than this, m
  depth_max_range_m: 4.5  # no depth beyond this, m
  depth_noise_base_m: 0.001  # depth noise sigma = base + quadratic * z^2: base, m
  depth_noise_quadratic_per_m: 0.0012  # depth noise sigma = base + quadratic * z^2: quadratic, 1/m
  depth_baseline_m: 0.075  # projector-camera baseline of the disparity quantisation, m
  depth_subpixel: 8  # disparity quantised to 1/N px (0 = no quantisation), 1/px
  depth_max_incidence_deg: 78.0  # no depth where the ray meets the surface more obliquely than this, deg
  depth_edge_jump_ratio: 0.05  # neighbours differing by more than this fraction of depth form an edge, ratio
  depth_edge_dropout_prob: 0.7  # probability that an edge pixel has no depth, probability
  depth_random_dropout_prob: 0.002  # probability that any pixel has no depth, probability
  visibility_stride_px: 4  # visible fraction of objects computed on every N-th pixel, px
  min_box_pixels: 30  # objects covering fewer pixels get no 2D box, px
  revisit_min_gap_s: 4.0  # revisit pairs are at least this far apart in time, s
  revisit_min_overlap: 0.5  # revisit pairs share at least this fraction of their views (both ways), fraction
  revisit_max_distance_m: 1.5  # revisit candidates: camera centres at most this far apart, m
  revisit_max_angle_deg: 60.0  # revisit candidates: viewing directions at most this far apart, deg
  revisit_depth_tolerance_m: 0.05  # a reprojected point counts as shared within this depth difference, m
  revisit_stride_px: 8  # overlap computed on every N-th pixel, px

# Trajectory and loop-closure evaluation (slam/evaluation/, `slam eval`).
evaluation:
  association_max_dt_s: 0.02  # stamp association: max |t_est - t_gt|, s
  rpe_delta_frames: 1  # RPE over pairs this many poses apart, -
  rpe_delta_s: 1.0  # second RPE over pairs this far apart, s
  loop_true_max_distance_m: 0.75  # a loop is true when GT camera centres are this close, m
  loop_true_max_angle_deg: 45.0  # ... and GT orientations differ by at most this, deg
  loop_min_time_gap_s: 10.0  # GT loop pairs must be at least this far apart in time, s
  loop_pose_max_error_m: 0.1  # accepted loop's estimated relative pose agrees with GT: translation, m
  loop_pose_max_error_deg: 5.0  # ... and rotation, deg
  landmark_match_distance_m: 0.5  # `slam eval semantics`: a landmark matches a ground-truth object of its class this close (aligned centroids), m
  landmark_position: box_centre  # `slam eval semantics` compares landmark and object box centres, or centroids, -
  landmark_min_gt_frames: 10  # ground-truth objects with a 2D box in fewer frames (seen from within landmark_max_gt_distance_m) are not counted in recall, frames
  landmark_max_gt_distance_m: 4.0  # only frames whose camera is within this of an object's box count towards landmark_min_gt_frames (the sensor gives no depth farther; 0: any distance), m
  semantic_box_margin_m: 0.03  # map points within this of a ground-truth object's box take its class, m
  semantic_class_aliases: {desk: table, tv: monitor}  # ground-truth class -> project class for semantic evaluation (others by equal name), -
  detection_iou_threshold: 0.5  # `slam eval detections`: a detection matches ground truth at this IoU, -
  detection_ap_method: 11point  # AP: mean of the max-precision envelope at recall 0, 0.1, ..., 1 (thesis), or its area, -

# `slam train-detector` (semantics/ssd_train.py, semantics/frcnn_train.py): network input, depth encodings, optimiser, augmentation; `ssd_*` and `frcnn_*` keys belong to that architecture only.
training:
  encoding_max_depth_m: 8.0  # depth encodings map [0, this] onto the colour scale, m
  overlay_grey_min: 0.6  # RGB-overlaid depth: grey image shifted into [min, max], lower end, -
  overlay_grey_max: 1.4  # RGB-overlaid depth: upper end of the grey interval, -
  ssd_input_width_px: 160  # network input width (stored in the weights), px
  ssd_input_height_px: 120  # network input height (stored in the weights), px
  epochs: 30  # passes over the training frames, epochs
  ssd_batch_size: 16  # frames per iteration, frames
  ssd_lr: 0.01  # AdamW peak learning rate (cosine decay to 1 %), 1/iteration
  weight_decay: 0.0001  # AdamW weight decay, -
  warmup_iterations: 100  # linear learning-rate warm-up, iterations
  seed: 0  # seed of initialisation, order and augmentation, -
  threads: 2  # torch.set_num_threads, threads
  max_minutes: 0.0  # stop (and save) after this wall time, 0 = no limit (then not reproducible), min
  ssd_match_iou: 0.5  # default boxes with IoU above this with a ground-truth box are positives, -
  ssd_neg_pos_ratio: 3.0  # hard negatives per positive in the class loss, ratio
  min_box_px: 6.0  # ground-truth boxes narrower or lower than this at the input size are ignored, px
  aug_crop_prob: 0.5  # probability of a random crop (zoom in), probability
  aug_crop_min_scale: 0.5  # smallest crop side, fraction of the image side
  aug_flip_prob: 0.5  # probability of a horizontal flip, probability
  aug_brightness: 0.25  # colour gain drawn in [1 - this, 1 + this], fraction
  aug_contrast: 0.25  # contrast factor drawn in [1 - this, 1 + this], fraction
  aug_saturation: 0.25  # saturation factor drawn in [1 - this, 1 + this], fraction
  labels_stamp_tolerance_s: 0.02  # labelled folders: a frame gets the boxes.json entry of the nearest stamp within this, s
  frcnn_input_width_px: 160  # frcnn: network input width (stored in the weights), px
  frcnn_input_height_px: 120  # frcnn: network input height (stored in the weights), px
  frcnn_batch_size: 8  # frcnn: frames per iteration, frames
  frcnn_lr: 0.01  # frcnn: AdamW peak learning rate (cosine decay to 1 %), 1/iteration

# The baselines of benchmarks/baselines.py: Open3D RGB-D odometry chained frame to frame and
# KISS-ICP on the depth clouds, tuned for indoor range.
benchmarks:
  open3d_min_depth_m: 0.3  # Open3D odometry: depth below this is ignored, m
  open3d_max_depth_m: 4.0  # Open3D odometry: depth beyond this is ignored (and truncated), m
  open3d_depth_diff_max_m: 0.03  # Open3D odometry: largest depth difference of a correspondence (Open3D default; 0.07 drifts twice as much on 7-Scenes), m
  kiss_min_range_m: 0.3  # KISS-ICP data.min_range, m
  kiss_max_range_m: 4.5  # KISS-ICP data.max_range (its default is 100 m for LiDAR), m
  kiss_voxel_size_m: 0.04  # KISS-ICP mapping.voxel_size, m
  kiss_stride_px: 4  # depth image subsampling for the KISS-ICP cloud, px
