"""`slam batch` on a real two-node Ray cluster started by the test on loopback (`ray start
--head` and a second node joined with `ray start --address`, both with one CPU): four sequences
from a manifest, one of them a bad input, and one run's worker process killed with SIGKILL while
it runs. The summary has four rows, three complete (the killed one retried, its trajectory
byte-identical to `slam run`'s), the bad one with its one-line error; `--resume` reruns nothing
complete. The cluster's processes are stopped at the end (by their ids, found by the test's own
Ray folder)."""

from __future__ import annotations

import csv
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest

from .conftest import ROOT, run_slam, small_synth_config

RAY = Path(sys.executable).parent / "ray"
# A loopback address of Linux (all of 127/8 is on `lo`): Ray replaces 127.0.0.1 itself with the
# machine's outward address (ray._private.services.resolve_ip_for_localhost), not this one.
LOOPBACK = "127.0.0.2"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _stop_processes_of(folder: str) -> None:
    """Terminate the processes whose command line names `folder` (the cluster's Ray folder), and
    their children: only this test's cluster, never another Ray on the machine."""
    found = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if p.pid != os.getpid() and any(folder in part for part in p.info["cmdline"] or ()):
                found += [p, *p.children(recursive=True)]
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    for p in found:
        try:
            p.terminate()
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(found, timeout=5)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(address, environment) of a head and a worker node, each with one CPU, on a loopback address."""
    folder = tempfile.mkdtemp(prefix="rt", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    token = tmp_path_factory.mktemp("ray") / "auth_token"
    token.write_text(secrets.token_hex(32))
    env = dict(os.environ, RAY_AUTH_TOKEN_PATH=str(token), RAY_USAGE_STATS_ENABLED="0",
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    port = _free_port()
    address = f"{LOOPBACK}:{port}"
    common = ["--node-ip-address", LOOPBACK, "--num-cpus", "1", "--disable-usage-stats"]
    try:
        for args in (["--head", "--port", str(port), "--include-dashboard", "false", "--temp-dir", folder],
                     ["--address", address]):
            res = subprocess.run([str(RAY), "start", *args, *common], env=env, capture_output=True, text=True, timeout=180)
            assert res.returncode == 0, res.stdout + res.stderr
        yield address, env
    finally:
        _stop_processes_of(folder)
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """An 80-frame synthetic sequence at 320x240, a file that is not a bag, and a manifest of
    four sequences over them (two of them the sequence's first frames)."""
    from slam.synth import write_sequence

    root = tmp_path_factory.mktemp("batch_inputs")
    write_sequence(root / "seq", small_synth_config(frames=80, seed=3))
    (root / "broken.bag").write_bytes(b"not a bag at all")
    (root / "suite.yaml").write_text(
        "sequences:\n"
        "  - {name: killed, path: seq}\n"
        "  - {name: first40, path: seq, frames: 40}\n"
        "  - {name: first30, path: seq, frames: 30, set: [loops.exclude_recent_s=5.0]}\n"
        "  - {name: bad, path: broken.bag}\n"
    )
    return root


def _batch(env: dict, *args) -> subprocess.Popen:
    cmd = [str(Path(sys.executable).parent / "slam"), "batch", *map(str, args)]
    if not Path(cmd[0]).exists():
        cmd = [sys.executable, "-m", "slam.cli", "batch", *map(str, args)]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(batch_dir: Path) -> dict[str, dict]:
    with open(batch_dir / "summary.csv", newline="") as f:
        return {row["name"]: row for row in csv.DictReader(f)}


def _kill_when_running(batch_dir: Path, name: str, proc: subprocess.Popen, timeout_s: float = 240) -> int:
    """Wait until the run `name` is under way (its attempt recorded, its config.yaml written, no
    report.json yet), then SIGKILL its worker process; the pid killed."""
    attempts = batch_dir / "tasks" / f"{name}.attempts"
    run = batch_dir / "runs" / name
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if attempts.exists() and (run / "config.yaml").exists():
            time.sleep(0.2)  # into its frames (80 of them: a second at least on a fast machine)
            assert not (run / "report.json").exists(), "the run finished before it could be killed"
            pid = json.loads(attempts.read_text().splitlines()[0])["pid"]
            os.kill(pid, signal.SIGKILL)
            return pid
        time.sleep(0.05)
    raise AssertionError(f"{name} never started: {proc.communicate()}")


def test_batch_on_two_nodes_with_a_bad_input_and_a_killed_worker(cluster, inputs: Path, tmp_path: Path) -> None:
    address, env = cluster
    out = tmp_path / "batch"
    proc = _batch(env, inputs / "suite.yaml", "--out", out, "--address", address, "--cpus-per-run", "1")
    killed_pid = _kill_when_running(out, "killed", proc)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 1, stderr  # one sequence failed
    assert "4 sequences: 3 complete, 1 failed" in stdout

    rows = _rows(out)
    assert list(rows) == ["killed", "first40", "first30", "bad"]
    assert [rows[n]["status"] for n in ("killed", "first40", "first30")] == ["complete"] * 3
    assert rows["killed"]["attempts"] == "2" and rows["first40"]["attempts"] == "1"
    attempts = [json.loads(line) for line in (out / "tasks" / "killed.attempts").read_text().splitlines()]
    assert attempts[0]["pid"] == killed_pid and attempts[1]["pid"] != killed_pid
    assert (rows["killed"]["frames"], rows["first40"]["frames"], rows["first30"]["frames"]) == ("80", "40", "30")
    bad = rows["bad"]
    assert bad["status"] == "failed" and bad["frames"] == ""
    assert bad["error"].startswith(f"error: {inputs / 'broken.bag'}: ") and "\n" not in bad["error"]
    for name in ("killed", "first40"):  # ground truth: ATE and loop columns filled
        assert 0 < float(rows[name]["ate_rmse_m"]) < 0.2 and rows[name]["loops_false"] != ""
        assert float(rows[name]["peak_memory_mb"]) > 50 and float(rows[name]["wall_s"]) > 0
    assert len({row["node"] for row in rows.values()}) == 2, "tasks ran on both nodes"
    html = (out / "summary.html").read_text()
    assert html.count("<tr class=") == 4 and 'href="runs/killed/report.html"' in html

    # the batch's loop candidates pooled: the three runs with ground truth (the bad one has no folder)
    res = run_slam("eval", "loops", out)
    assert res.returncode == 0, res.stderr
    assert "runs pooled              3\n" in res.stdout and (out / "loops_pr.png").exists()

    # the retried run is the run `slam run` makes of the same input, byte for byte
    res = run_slam("run", "--dataset", inputs / "seq", "--out", tmp_path / "single")
    assert res.returncode == 0, res.stderr
    for name in ("trajectory.tum", "keyframes.tum"):
        assert (tmp_path / "single" / name).read_bytes() == (out / "runs" / "killed" / name).read_bytes(), name

    # --resume: the three complete runs are not run again, the bad one is
    stamps = {n: (out / "runs" / n / "report.json").stat().st_mtime_ns for n in ("killed", "first40", "first30")}
    again = _batch(env, inputs / "suite.yaml", "--out", out, "--address", address, "--resume")
    stdout, stderr = again.communicate(timeout=600)
    assert again.returncode == 1, stderr
    assert "3 of 4 sequences finished already, 1 to run" in stderr
    rows2 = _rows(out)
    assert [rows2[n]["resumed"] for n in rows2] == ["yes", "yes", "yes", "no"]
    assert rows2["killed"]["attempts"] == "2" and rows2["bad"]["attempts"] == "2"
    assert {n: (out / "runs" / n / "report.json").stat().st_mtime_ns for n in stamps} == stamps
    assert len((out / "tasks" / "killed.attempts").read_text().splitlines()) == 2


def test_batch_refuses_bad_manifests_and_a_used_folder(inputs: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("sequences:\n  - {path: seq, frame: 10}\n")
    res = run_slam("batch", bad, "--out", tmp_path / "b")
    assert res.returncode == 2 and res.stderr.startswith(f"error: {bad}: unknown key 'frame'") and res.stderr.count("\n") == 1
    bad.write_text(f"sequences:\n  - {{path: {inputs / 'seq'}, frames: 10-20}}\n")
    res = run_slam("batch", bad, "--out", tmp_path / "b")
    assert res.returncode == 2 and 'a number of frames N or a range "A:B"' in res.stderr
    bad.write_text(f"- {{name: x, path: {inputs / 'seq'}}}\n- {{name: x, path: {inputs / 'seq'}}}\n")
    res = run_slam("batch", bad, "--out", tmp_path / "b")
    assert res.returncode == 2 and "two sequences are named 'x'" in res.stderr
    bad.write_text(f"- {{path: {inputs / 'seq'}, set: [loops.no_such_key=1]}}\n")
    res = run_slam("batch", bad, "--out", tmp_path / "b")
    assert res.returncode == 2 and "no_such_key" in res.stderr and res.stderr.count("\n") == 1
    used = tmp_path / "used"
    (used / "runs").mkdir(parents=True)
    res = run_slam("batch", inputs / "seq", "--out", used)
    assert res.returncode == 2 and "holds a batch already" in res.stderr


def test_manifest_names_and_precedence(inputs: Path, tmp_path: Path) -> None:
    from slam.batch.manifest import expand_inputs

    (tmp_path / "fast.yaml").write_text("loops:\n  expand_neighbours: 0\n  exclude_recent_s: 7.0\n")
    manifest = tmp_path / "m.yaml"
    manifest.write_text(
        f"defaults: {{set: [loops.exclude_recent_s=3.0], detector: none}}\n"
        f"sequences:\n"
        f"  - {inputs / 'seq'}\n"
        f"  - {{path: {inputs / 'seq'}, config: fast.yaml, frames: 12}}\n"
        f"  - {{path: {inputs / 'seq'}, name: own, set: [loops.exclude_recent_s=9.0]}}\n"
        f"  - {{path: {inputs / 'seq'}, name: part, frames: '5:30'}}\n"
    )
    items = expand_inputs([inputs / "seq", manifest], [], ["loops.exclude_recent_s=1.0", "source.max_frames=50"])
    assert [it.name for it in items] == ["seq", "seq-2", "seq-3", "own", "part"]
    # the command's --set, then the manifest's defaults, then the entry's own keys
    assert [it.config.loops.exclude_recent_s for it in items] == [1.0, 3.0, 3.0, 9.0, 3.0]
    assert [it.config.source.max_frames for it in items] == [50, 50, 12, 50, 50]
    assert [it.config.source.frames for it in items] == [None, None, None, None, "5:30"]  # a range, as --frames 5:30
    # a config file of the entry (relative to the manifest) applies to it alone, below every --set
    assert [it.config.loops.expand_neighbours == 0 for it in items] == [False, False, True, False, False]
