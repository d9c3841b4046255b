"""The GTSAM factor graph of keyframe poses (graph.py); later also object landmarks."""
