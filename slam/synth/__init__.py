"""Synthetic indoor RGB-D worlds with complete ground truth (`slam synth`, `slam demo`).

layout: houses and furniture; textures: procedural surfaces; camera_path: walking tours with
revisits (another walk per session); changes: objects moved or removed in a session; render:
colour, Kinect-like depth and masks by ray casting (other lights per session); revisits:
overlapping frame pairs; writer: the sequence folder (docs/synthetic.md describes every file).
"""

from slam.synth.writer import SynthSummary, make_world, synth_camera, write_sequence

__all__ = ["SynthSummary", "make_world", "synth_camera", "write_sequence"]
