"""Localisation in saved maps and multi-session mapping (issue 20's targets), with the real CLI.

Parts (`--parts`, default all):
- `7scenes`: `slam run --frames 0:600` of ../shared's redkitchen, then `slam localize --map` that
  run `--frames 600:1000`: frames localised, first localised frame, position RMSE in the map's
  frame (the map run aligned once to the reference, the same transform for the localised part)
  against the dataset's KinectFusion poses and against pgt-sfm.tum; and the speed of the
  localisation against `slam run` on the same 400 frames.
- `synth`: session 1 of the default house (360 frames) mapped, session 2 (`slam synth --session 2`)
  localised in it, speed against `slam run` of session 2; a different house (seed 1) localised in
  the same map (nothing may be localised).
- `sessions`: sessions 1 and 2 (with `--moved`) merged by `slam run --map` with the shipped SSD
  detector (`--sessions-detector`; `gt`: each session's ground-truth boxes as a file detector, the
  session logic measured without the detector's misses): landmark precision / recall against
  session 2's objects.json, duplicates, the moved objects' landmarks.

Every run is detector-free except `sessions`. Prints the CPU model beside the figures.
Usage: python benchmarks/localisation.py [--out DIR] [--parts 7scenes,synth,sessions] [--moved 3] [--sessions-detector ssd:rgb|gt|SPEC]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from compare import cpu_model  # noqa: E402  (benchmarks/compare.py)

from slam.evaluation.localisation import score_localisation  # noqa: E402

REDKITCHEN = ROOT.parent / "shared" / "data" / "7scenes-redkitchen"


def slam(*args: object) -> tuple[float, str]:
    exe = Path(sys.executable).parent / "slam"
    cmd = ([str(exe)] if exe.exists() else [sys.executable, "-m", "slam.cli"]) + [str(a) for a in args]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-800:]}")
    return time.perf_counter() - t0, res.stdout.strip()


def report(run: Path) -> dict:
    return json.loads((run / "report.json").read_text())


def localisation_row(name: str, map_run: Path, loc: Path, references: dict[str, Path | None]) -> dict:
    r = report(loc)
    row = {"case": name, "frames": r["frames"], "localised": r["localised_frames"],
           "fraction": r["localised_fraction"], "first_frame": r["first_localised_frame"],
           "first_after_s": r["first_localised_after_s"], "by_method": r["frames_by_method"],
           "fps": r["frames_per_second"], "frames_per_cpu_s": r["frames_per_cpu_second"]}
    if r["localised_frames"]:
        for ref_name, ref in references.items():
            e = score_localisation(map_run, loc, ref)
            row[f"rmse_cm_{ref_name}"] = round(100 * e.rmse_m, 2)
            row[f"max_cm_{ref_name}"] = round(100 * e.max_m, 1)
    return row


def speed_row(name: str, mapping: Path, loc: Path) -> dict:
    m, l_ = report(mapping), report(loc)
    return {"case": name, "mapping_fps": m["frames_per_second"], "localisation_fps": l_["frames_per_second"],
            "mapping_frames_per_cpu_s": m["frames_per_cpu_second"], "localisation_frames_per_cpu_s": l_["frames_per_cpu_second"],
            "ratio_cpu": round(l_["frames_per_cpu_second"] / m["frames_per_cpu_second"], 3)}


def part_7scenes(out: Path) -> list[dict]:
    d = REDKITCHEN
    slam("run", "--dataset", d, "--frames", "0:600", "--detector", "none", "--out", out / "k_map", "--overwrite")
    slam("localize", "--map", out / "k_map", "--dataset", d, "--frames", "600:1000", "--out", out / "k_loc", "--overwrite")
    slam("run", "--dataset", d, "--frames", "600:1000", "--detector", "none", "--out", out / "k_run_600", "--overwrite")
    refs = {"kinectfusion": None, "sfm": d / "pgt-sfm.tum"}
    return [localisation_row("7scenes 600:1000 in map 0:600", out / "k_map", out / "k_loc", refs),
            reference_floor_row(out / "k_map", out / "k_loc", d / "pgt-sfm.tum"),
            speed_row("7scenes 600:1000 speed", out / "k_run_600", out / "k_loc")]


def reference_floor_row(map_run: Path, loc: Path, sfm_tum: Path) -> dict:
    """The two references scored against each other by the same rule: the SfM poses of the map
    run's frames are the "map" (aligned once to the KinectFusion poses), those of the localised
    frames the "localisation". An estimate that agreed with one reference exactly would score
    this against the other: the floor of a target stated against either."""
    from slam.evaluation.localisation import error_in_map_frame, map_alignment
    from slam.trajectory import read_tum
    from slam.types import Trajectory

    sfm = read_tum(sfm_tum)

    def like(run: Path) -> Trajectory:  # the SfM poses at the run's ground-truth stamps
        stamps = read_tum(run / "groundtruth.tum").stamps_s
        keep = np.isin(np.round(sfm.stamps_s, 4), np.round(stamps, 4))
        return Trajectory(sfm.stamps_s[keep], sfm.T_world_cam[keep])

    kf_map, kf_loc = read_tum(map_run / "groundtruth.tum"), read_tum(loc / "groundtruth.tum")
    e = error_in_map_frame(like(loc), kf_loc, map_alignment(like(map_run), kf_map))
    return {"case": "7scenes references: SfM poses scored against KinectFusion's, same rule",
            "frames": e.frames, "rmse_cm": round(100 * e.rmse_m, 2), "max_cm": round(100 * e.max_m, 1)}


def part_synth(out: Path) -> list[dict]:
    s1, s2, other = out / "s1", out / "s2", out / "other"
    for seq, args in ((s1, ()), (s2, ("--session", "2")), (other, ("--seed", "1"))):
        if not (seq / "rgb.txt").exists():
            slam("synth", "--out", seq, *args, "--overwrite")
    slam("run", "--dataset", s1, "--detector", "none", "--out", out / "s1_map", "--overwrite")
    slam("localize", "--map", out / "s1_map", "--dataset", s2, "--out", out / "s2_loc", "--overwrite")
    slam("run", "--dataset", s2, "--detector", "none", "--out", out / "s2_run", "--overwrite")
    slam("localize", "--map", out / "s1_map", "--dataset", other, "--out", out / "other_loc", "--overwrite")
    return [localisation_row("synth session 2 in session 1", out / "s1_map", out / "s2_loc", {"gt": None}),
            speed_row("synth session 2 speed", out / "s2_run", out / "s2_loc"),
            localisation_row("synth other house (seed 1) in session 1", out / "s1_map", out / "other_loc", {})]


def _session_detector(seq: Path, detector: str) -> list[str]:
    """The `--detector` arguments of a session's run: the spec itself, or for `gt` the sequence's
    own ground-truth boxes of the shipped SSD's classes as a file detector, with those classes
    (the session logic measured without the detector's misses, on the same classes)."""
    if detector != "gt":
        return ["--detector", detector]
    from semantics.ssd import load_weights, resolve_weights
    from slam.config import load_config
    from slam.synth.detections import write_ground_truth_detections

    ssd = [c for c in load_weights(resolve_weights("rgb"))[1].class_names if c != "background"]
    path = write_ground_truth_detections(seq, seq.parent / f"{seq.name}_gt_boxes.json", ssd)
    project = list(load_config().semantics.classes)  # kept: the COCO class map names them
    return ["--detector", f"file:{path}", "--set", f"semantics.classes=[{', '.join(project + [c for c in ssd if c not in project])}]"]


def part_sessions(out: Path, moved: int, detector: str) -> list[dict]:
    s1, s2 = out / "s1", out / f"s2_moved{moved}"
    if not (s1 / "rgb.txt").exists():
        slam("synth", "--out", s1, "--overwrite")
    if not (s2 / "rgb.txt").exists():
        slam("synth", "--out", s2, "--session", "2", "--moved", moved, "--overwrite")
    tag = detector.replace(":", "_")
    m1, m12 = out / f"m1_{tag}", out / f"m12_{tag}"
    slam("run", "--dataset", s1, *_session_detector(s1, detector), "--out", m1, "--overwrite")
    slam("run", "--map", m1, "--dataset", s2, *_session_detector(s2, detector), "--out", m12, "--overwrite")
    _, text = slam("eval", "semantics", m12, "--gt", s2)
    r = report(m12)
    return [{"case": f"sessions 1+2 (moved {moved}, detector {detector})", "prior_map": r["prior_map"], "eval_semantics": text}]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_localisation")
    ap.add_argument("--parts", default="7scenes,synth,sessions")
    ap.add_argument("--moved", type=int, default=3)
    ap.add_argument("--sessions-detector", default="ssd:rgb", help="detector of the sessions part: a --detector spec, or gt (the generator's boxes)")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    print(f"CPU: {cpu_model()}")
    parts = a.parts.split(",")
    rows = []
    if "7scenes" in parts:
        rows += part_7scenes(a.out)
    if "synth" in parts:
        rows += part_synth(a.out)
    if "sessions" in parts:
        rows += part_sessions(a.out, a.moved, a.sessions_detector)
    for row in rows:
        print(json.dumps(row))


if __name__ == "__main__":
    main()
