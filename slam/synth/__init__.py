"""Synthetic indoor RGB-D worlds with complete ground truth (`slam synth`, `slam demo`).

layout: houses and furniture; textures: procedural surfaces; camera_path: walking tours with
revisits; render: colour, Kinect-like depth and masks by ray casting; revisits: overlapping frame
pairs; writer: the sequence folder (docs/synthetic.md describes every file).
"""

from slam.synth.writer import SynthSummary, make_world, synth_camera, write_sequence

__all__ = ["SynthSummary", "make_world", "synth_camera", "write_sequence"]
