# The thesis' 3D semantic mapping setting (§5.2.3): the detector runs on keyframes only, and it is
# SSD-RGB fused with SSD-D at the detection level (Table 5.3's best: both networks' boxes pooled
# into one NMS); median-flow tracking still carries the boxes between keyframes; the map's points
# are labelled by the box-level rule of §4.3.
#   slam run --dataset SEQ --out OUT --config thesis-mapping
# (or --config config/thesis-mapping.yaml); benchmarks/thesis_mapping.py runs it on the demo house.
semantics:
  detector: ssd:rgb,depth_jet
  fusion:
    level: detection
  detection:
    every_n_frames: 1000000   # no periodic detection: only on keyframes (and the first frame)
  labels:
    mode: boxes               # the thesis' box-level rule (§4.3): every point in a box takes its class
    background_boost: 0.10    # and its ten per cent for the points in no box
    max_box_score: 0.99       # a box's score as it is (only kept off 1, so no class reaches 0)
semantic_stage:
  detect_on_keyframes: true
