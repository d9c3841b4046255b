"""The run report (slam/report/) and `slam view`: a real run folder from `slam run` on the first
120 real 7-Scenes frames, opened with a real headless chromium; every image must load."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from slam.config import load_config, load_tools_config
from slam.errors import InputError
from slam.evaluation.report import evaluate_trajectory_files, read_loops_csv
from slam.export import write_semantic_map_ply
from slam.report import save_keyframe_thumbnail, write_report
from slam.report.files import read_landmarks, read_ply, read_semantic_map, thumbnail_paths
from slam.report.html import build_report
from slam.trajectory import read_tum
from tests.conftest import YOLOX, run_slam

FRAMES = 120
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
]
IMG_CHECK_JS = """<script>window.addEventListener('load', function () {
  var a = []; for (var i = 0; i < document.images.length; i++) { var im = document.images[i];
  a.push(im.complete ? im.naturalWidth : -1); }
  var d = document.createElement('pre'); d.id = 'img-check'; d.textContent = JSON.stringify(a);
  document.body.appendChild(d); });</script>"""


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    pytest.skip("no chromium on this machine (Debian: apt-get install -y chromium); the report could not be opened")


def _write_ply_binary(path: Path, props: dict[str, np.ndarray], comment: str = "class 0 chair") -> None:
    kinds = {np.dtype("f4"): "float", np.dtype("u1"): "uchar", np.dtype("i4"): "int", np.dtype("f8"): "double"}
    n = len(next(iter(props.values())))
    header = ["ply", "format binary_little_endian 1.0", f"comment {comment}", f"element vertex {n}"]
    header += [f"property {kinds[a.dtype]} {name}" for name, a in props.items()]
    header.append("end_header")
    rec = np.zeros(n, dtype=[(k, "<" + a.dtype.str[1:]) for k, a in props.items()])
    for k, a in props.items():
        rec[k] = a
    path.write_bytes(("\n".join(header) + "\n").encode() + rec.tobytes())


def _add_semantics(run_dir: Path, redkitchen: Path) -> None:
    """semantic_map.ply, landmarks.json and keyframe thumbnails from real frames: depth
    back-projected with the run's own poses, class ids from the real YOLOX-nano detector's
    boxes (where the model is there), landmarks from each detected class's points."""
    from slam.sources import open_dataset

    cfg = load_config([], [f"source.max_frames={FRAMES}"])
    src = open_dataset(redkitchen, cfg)
    est = read_tum(run_dir / "trajectory.tum")
    detector = None
    if YOLOX.exists():
        from semantics.detector import make_detector

        detector = make_detector(f"onnx:{YOLOX}", cfg.semantics)
    names = cfg.semantics.classes
    background = len(names)
    pts, cls, conf = [], [], []
    for frame in src:
        if frame.index % 40:
            continue
        det = detector.detect(frame.rgb, frame.depth_m, frame.stamp_s) if detector is not None else None
        boxes = det.boxes_xyxy if det is not None else np.zeros((0, 4))
        labels = [names[c] for c in det.class_ids] if det is not None else []
        save_keyframe_thumbnail(run_dir, frame.stamp_s, frame.rgb, boxes, labels, 200)
        s = 8
        d = frame.depth_m[::s, ::s]
        v, u = np.nonzero(d > 0)
        z = d[v, u].astype(np.float64)
        c = frame.camera
        p_cam = np.stack([(u * s - c.cx) / c.fx * z, (v * s - c.cy) / c.fy * z, z, np.ones_like(z)], axis=1)
        T = est.T_world_cam[np.argmin(np.abs(est.stamps_s - frame.stamp_s))]  # the run's world frame
        ids = np.full(len(z), background)
        score = np.full(len(z), 0.5)
        if det is not None:
            for b, k, sc in zip(det.boxes_xyxy, det.class_ids, det.scores):
                inside = (u * s >= b[0]) & (u * s <= b[2]) & (v * s >= b[1]) & (v * s <= b[3])
                ids[inside], score[inside] = k, sc
        pts.append((p_cam @ T.T)[:, :3])
        cls.append(ids)
        conf.append(score)
    P, K, S = np.concatenate(pts), np.concatenate(cls), np.concatenate(conf)
    dist = np.full((len(P), background + 1), 0.0)
    dist[np.arange(len(P)), K] = S
    dist += (1.0 - S[:, None]) / background * (np.arange(background + 1) != K[:, None])
    write_semantic_map_ply(run_dir / "semantic_map.ply", P, dist, names)
    landmarks = []
    for k in sorted(set(K.tolist()) - {background}) or [background]:
        sel = P[K == k]
        lo, hi = np.percentile(sel, 10, axis=0), np.percentile(sel, 90, axis=0)
        yaw = 0.3 * len(landmarks)
        R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        landmarks.append({
            "id": len(landmarks), "class": (list(names) + ["background"])[k], "class_id": int(k),
            "confidence": float(S[K == k].mean()), "centroid_m": sel.mean(axis=0).tolist(),
            "box": {"centre_m": ((lo + hi) / 2).tolist(), "size_m": (hi - lo).tolist(), "rotation": R.tolist(), "yaw_rad": yaw},
        })
    doc = {"format": "semantic-slam landmarks", "version": 1, "classes": list(names) + ["background"], "landmarks": landmarks}
    (run_dir / "landmarks.json").write_text(json.dumps(doc))


def _add_loops_if_none(run_dir: Path) -> None:
    """120 frames hold no revisit: when the run verified no candidate, loops.csv gets candidates
    between real keyframes of the run (three accepted, two rejected) so the drawing is exercised."""
    if len(read_loops_csv(run_dir / "loops.csv")):
        return
    kf = read_tum(run_dir / "keyframes.tum").stamps_s
    rows = ["query_stamp,match_stamp,score,inliers,accepted"]
    for j, q in enumerate(range(len(kf) - 1, len(kf) - 6, -1)):
        rows.append(f"{kf[q]:.6f},{kf[j]:.6f},{0.9 - 0.1 * j:.3f},{100 - 10 * j},{'true' if j < 3 else 'false'}")
    (run_dir / "loops.csv").write_text("\n".join(rows) + "\n")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, redkitchen) -> Path:
    out = tmp_path_factory.mktemp("report") / "run"
    # 4 s of frames: ground-truth loop pairs need a shorter time gap than the default 10 s
    res = run_slam("run", "--dataset", redkitchen, "--out", out, "--set", f"source.max_frames={FRAMES}",
                   "--set", "evaluation.loop_min_time_gap_s=2.0")
    assert res.returncode == 0, res.stderr
    for name in ("trajectory.tum", "keyframes.tum", "groundtruth.tum", "loops.csv", "report.json"):
        assert (out / name).exists(), f"slam run wrote no {name}"
    _add_loops_if_none(out)
    if not (out / "semantic_map.ply").exists():
        _add_semantics(out, redkitchen)
    return out


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.srcs: list[str] = []
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.srcs.append(a.get("src", ""))
        for key in ("href", "src"):
            if key in a and tag != "img":
                self.links.append(a[key])


def test_report_is_self_contained_and_every_image_loads_in_chromium(run_dir: Path, tmp_path: Path) -> None:
    path = write_report(run_dir)
    assert path == run_dir / "report.html"
    text = path.read_text()
    _, content = build_report(run_dir)
    parser = _Images()
    parser.feed(text)
    assert all(s.startswith(("data:image/png;base64,", "data:image/jpeg;base64,")) for s in parser.srcs)
    assert not parser.links, f"external references: {parser.links}"
    # trajectory, error, loops, PR, stages, semantic map = 6 plots, plus the thumbnails
    thumbs = min(len(thumbnail_paths(run_dir)), load_config().report.max_thumbnails)
    assert thumbs >= 3
    assert len(parser.srcs) == content.images == 6 + thumbs
    assert content.skipped == {}

    exe = _chromium()
    page = tmp_path / "check.html"
    page.write_text(text.replace("</body>", IMG_CHECK_JS + "</body>"))
    flags = CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'profile'}"]
    res = subprocess.run([exe, *flags, "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                         capture_output=True, text=True, timeout=90)
    assert res.returncode == 0, res.stderr[-2000:]
    start = res.stdout.index('<pre id="img-check">') + len('<pre id="img-check">')
    widths = json.loads(res.stdout[start:res.stdout.index("</pre>", start)])
    assert len(widths) == len(parser.srcs)
    assert all(w > 0 for w in widths), f"images that did not load: {widths}"

    shot = tmp_path / "shot.png"
    res = subprocess.run([exe, *flags, f"--screenshot={shot}", "--window-size=1100,1600", page.as_uri()],
                         capture_output=True, text=True, timeout=90)
    assert res.returncode == 0 and shot.exists(), res.stderr[-2000:]
    import cv2

    img = cv2.imread(str(shot))
    assert img.shape[:2] == (1600, 1100)
    assert img.std() > 20  # text and plots, not a blank page


def test_summary_ate_is_the_evaluation_of_the_run_files(run_dir: Path) -> None:
    _, content = build_report(run_dir)
    rows = dict(content.summary)
    m = evaluate_trajectory_files(run_dir / "trajectory.tum", run_dir / "groundtruth.tum", load_tools_config().evaluation)
    assert rows["ATE RMSE"].startswith(f"{100 * m.ate_rmse_m:.2f} cm")
    assert m.ate_rmse_m < 0.10  # the real pipeline on 4 s of the kitchen
    assert rows["frames"] == str(FRAMES)
    loops = read_loops_csv(run_dir / "loops.csv")
    assert rows["loops"].startswith(f"{int(loops.accepted.sum())} accepted, {int((~loops.accepted).sum())} rejected")
    report = json.loads((run_dir / "report.json").read_text())
    assert rows["frames per second"] == f"{float(report['frames_per_second']):.2f}"


def test_report_of_a_bare_run_notes_the_missing_sections(run_dir: Path, tmp_path: Path) -> None:
    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(run_dir / "trajectory.tum", bare / "trajectory.tum")
    text, content = build_report(bare)
    assert content.images == 1  # the trajectory alone, without ground truth
    assert set(content.skipped) == {
        "Translation error over time", "Loop closures", "Loop closure precision / recall",
        "Time per frame by stage", "Semantic map", "Keyframes with tracked boxes",
    }
    assert "no ground truth" in text and "no keyframe thumbnails" in text
    with pytest.raises(InputError, match="run folder does not exist"):
        write_report(tmp_path / "missing")


def test_cli_report_and_view(run_dir: Path, tmp_path: Path) -> None:
    import cv2

    (run_dir / "report.html").unlink(missing_ok=True)
    res = run_slam("report", run_dir)
    assert res.returncode == 0, res.stderr
    assert (run_dir / "report.html").stat().st_size > 50_000

    png = tmp_path / "map.png"
    res = run_slam("view", run_dir, "--png", png)
    assert res.returncode == 0, res.stderr
    assert "semantic map" in res.stdout
    rc = load_config().report
    img = cv2.imread(str(png))
    assert img.shape[:2] == (rc.view_height_px, rc.view_width_px)
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # class colours, labels, trajectory

    bare = tmp_path / "bare"
    bare.mkdir()
    shutil.copy(run_dir / "trajectory.tum", bare / "trajectory.tum")
    res = run_slam("view", bare, "--png", tmp_path / "traj.png")
    assert res.returncode == 0 and "trajectory: 120 poses" in res.stdout, res.stderr
    assert cv2.imread(str(tmp_path / "traj.png")).std() > 5

    res = run_slam("view", tmp_path / "nothing", "--png", tmp_path / "x.png")
    assert res.returncode == 2 and "run folder does not exist" in res.stderr


def test_semantic_files_read_back(run_dir: Path, tmp_path: Path) -> None:
    smap = read_semantic_map(run_dir)
    assert smap is not None and len(smap) > 1000 and smap.class_ids is not None
    names = load_config().semantics.classes
    assert smap.class_names == tuple(names) + ("background",)  # from the PLY header comments
    assert smap.class_ids.max() <= len(names)
    lms = read_landmarks(run_dir, names)
    assert lms and all(lm.centroid_m.shape == (3,) for lm in lms)
    doc = json.loads((run_dir / "landmarks.json").read_text())["landmarks"]
    for lm, d in zip(lms, doc):
        assert lm.label == d["class"]
        corners = lm.corners_m()
        np.testing.assert_allclose(corners.mean(axis=0), d["box"]["centre_m"], atol=1e-9)
        R = np.array(d["box"]["rotation"])
        local = (corners - d["box"]["centre_m"]) @ R  # box frame: |coordinates| = size / 2
        np.testing.assert_allclose(np.abs(local), np.broadcast_to(np.array(d["box"]["size_m"]) / 2, local.shape), atol=1e-9)

    # ascii and binary PLY give the same vertices; a truncated file is an InputError
    xyz = np.arange(12, dtype="f4").reshape(4, 3)
    rgb = np.array([[0, 128, 255]] * 4, dtype="u1")
    binary = tmp_path / "b.ply"
    _write_ply_binary(binary, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]})
    ascii_ = tmp_path / "a.ply"
    ascii_.write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
        + "".join(f"{a} {b} {c} 0 128 255\n" for a, b, c in xyz)
    )
    (a, _), (b, comments) = read_ply(ascii_), read_ply(binary)
    assert comments == ["class 0 chair"]
    for k in ("x", "y", "z", "red", "blue"):
        np.testing.assert_array_equal(a[k], b[k])
    assert b["blue"].dtype == np.uint8 and b["z"][-1] == 11.0
    binary.write_bytes(binary.read_bytes()[:-5])
    with pytest.raises(InputError, match="truncated"):
        read_ply(binary)
