"""Tests of backend/graph.py: a square trajectory with injected odometry drift, closed by a loop."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from backend.graph import PoseGraph
from slam.config import load_config
from slam.types import LoopConstraint, OdometryEdge

ODOM_SIGMAS = np.array([0.02] * 3 + [0.02] * 3)  # rad, m
LOOP_SIGMAS = np.array([0.01] * 3 + [0.01] * 3)


def _T(yaw_rad: float = 0.0, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", yaw_rad).as_matrix()  # camera y points down: yaw about y
    T[:3, 3] = t
    return T


def _square() -> list[np.ndarray]:
    """A 2 m square walked forward (camera z) with a 90 deg turn at each corner; 17 keyframes, the
    last one back at the first's pose."""
    poses, cur = [], np.eye(4)
    for _side in range(4):
        for _ in range(4):
            poses.append(cur.copy())
            cur = cur @ _T(t=(0.0, 0.0, 0.5))
        cur = cur @ _T(np.pi / 2)
    poses.append(cur.copy())
    return poses


def _drifting_graph(gt: list[np.ndarray], **overrides) -> PoseGraph:
    """Odometry edges carry a bias of 0.7 deg yaw and 1 cm sideways per edge."""
    sets = [f"backend.{k}={v}" for k, v in overrides.items()]
    graph = PoseGraph(load_config(overrides=sets).backend)
    bias = _T(np.deg2rad(0.7), (0.01, 0.0, 0.0))
    graph.add_keyframe(0, gt[0], None)
    for i in range(1, len(gt)):
        rel = np.linalg.inv(gt[i - 1]) @ gt[i] @ bias
        graph.add_keyframe(i, gt[i], OdometryEdge(i - 1, i, rel, ODOM_SIGMAS))
    return graph


def _position_errors_m(graph: PoseGraph, gt: list[np.ndarray]) -> np.ndarray:
    poses = graph.poses()
    return np.array([np.linalg.norm(poses[i][:3, 3] - gt[i][:3, 3]) for i in range(len(gt))])


def _true_loop(gt: list[np.ndarray]) -> LoopConstraint:
    n = len(gt) - 1
    return LoopConstraint(n, 0, np.linalg.inv(gt[0]) @ gt[n], LOOP_SIGMAS, score=0.9, inliers=120)


@pytest.mark.parametrize("kernel", ["cauchy", "huber", "dcs", "none"])
def test_true_loop_removes_drift(kernel: str) -> None:
    gt = _square()
    graph = _drifting_graph(gt, loop_robust_kernel=kernel)
    before = _position_errors_m(graph, gt)
    assert 0.2 < before[-1] < 0.4  # the injected drift: ~27 cm at the end

    decision = graph.add_loop(_true_loop(gt))

    assert decision.accepted, decision.reason
    assert decision.innovation_chi2 < decision.gate_chi2
    assert graph.num_loops_accepted == 1 and graph.num_loops_rejected == 0
    after = _position_errors_m(graph, gt)
    assert after[-1] < 0.01  # the end is pinned back to the start
    assert after[-1] < before[-1] / 20
    assert after.mean() < before.mean() / 3  # the whole loop is corrected, not just its end
    assert after.max() < 0.08


def test_keyframe_after_loop_continues_from_corrected_pose() -> None:
    gt = _square()
    graph = _drifting_graph(gt)
    assert graph.add_loop(_true_loop(gt)).accepted
    n = len(gt) - 1
    step = _T(t=(0.0, 0.0, 0.5))
    graph.add_keyframe(n + 1, np.eye(4), OdometryEdge(n, n + 1, step, ODOM_SIGMAS))
    assert np.linalg.norm(graph.pose(n + 1)[:3, 3] - (gt[n] @ step)[:3, 3]) < 0.02


def test_false_loop_is_rejected_and_leaves_poses_unchanged() -> None:
    gt = _square()
    graph = _drifting_graph(gt)
    poses_before = graph.poses()
    error_before = graph.total_error()
    n = len(gt) - 1
    wrong = np.linalg.inv(gt[0]) @ gt[n]
    wrong[:3, 3] += (3.0, 0.0, 0.0)  # 3 m off

    decision = graph.add_loop(LoopConstraint(n, 0, wrong, LOOP_SIGMAS, score=0.9, inliers=80))

    assert not decision.accepted
    assert decision.innovation_chi2 > decision.gate_chi2
    assert graph.num_loops_rejected == 1 and graph.num_loops_accepted == 0
    assert graph.total_error() == error_before
    for k, T in graph.poses().items():
        assert np.array_equal(T, poses_before[k])
    # the true loop is still accepted afterwards: the rejected one left nothing behind
    assert graph.add_loop(_true_loop(gt)).accepted
    assert _position_errors_m(graph, gt)[-1] < 0.01


def test_loop_rotated_by_20_degrees_is_rejected() -> None:
    gt = _square()
    graph = _drifting_graph(gt)
    n = len(gt) - 1
    wrong = np.linalg.inv(gt[0]) @ gt[n] @ _T(np.deg2rad(20.0))
    decision = graph.add_loop(LoopConstraint(n, 0, wrong, LOOP_SIGMAS, score=0.5, inliers=40))
    assert not decision.accepted


def test_loop_to_unknown_keyframe_is_rejected() -> None:
    gt = _square()
    graph = _drifting_graph(gt)
    decision = graph.add_loop(LoopConstraint(99, 0, np.eye(4), LOOP_SIGMAS, score=0.9, inliers=100))
    assert not decision.accepted and "99" in decision.reason


def test_edges_must_chain_keyframes() -> None:
    graph = PoseGraph(load_config().backend)
    graph.add_keyframe(0, np.eye(4), None)
    with pytest.raises(ValueError):
        graph.add_keyframe(1, np.eye(4), None)
    with pytest.raises(ValueError):
        graph.add_keyframe(2, np.eye(4), OdometryEdge(5, 2, np.eye(4), ODOM_SIGMAS))
    with pytest.raises(ValueError):
        graph.add_keyframe(1, np.eye(4), OdometryEdge(0, 1, np.eye(4), np.zeros(6)))


def test_first_keyframe_is_anchored_at_its_guess() -> None:
    T0 = _T(0.3, (1.0, -2.0, 0.5))
    graph = PoseGraph(load_config().backend)
    graph.add_keyframe(7, T0, None)
    graph.add_keyframe(9, np.eye(4), OdometryEdge(7, 9, _T(t=(0.0, 0.0, 1.0)), ODOM_SIGMAS))
    assert np.allclose(graph.pose(7), T0, atol=1e-6)
    assert np.allclose(graph.pose(9), T0 @ _T(t=(0.0, 0.0, 1.0)), atol=1e-6)


def test_g2o_file_is_readable_by_gtsam(tmp_path) -> None:
    gt = _square()
    graph = _drifting_graph(gt)
    assert graph.add_loop(_true_loop(gt)).accepted
    path = tmp_path / "graph.g2o"
    graph.write_g2o(path)

    factors, values = gtsam.readG2o(str(path), True)
    assert values.size() == len(gt)  # one vertex per keyframe
    assert factors.size() == len(gt) - 1 + 1  # odometry edges + the loop
    assert np.allclose(values.atPose3(16).matrix(), graph.pose(16), atol=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == ["graph.g2o"]  # no temporary file left


def test_extra_edges_reduce_drift_and_are_written(tmp_path) -> None:
    gt = _square()
    plain = _drifting_graph(gt)
    graph = _drifting_graph(gt)
    # exact edges i-2 -> i (as covisibility edges would be) halve the chain's bias
    extra = [OdometryEdge(i - 2, i, np.linalg.inv(gt[i - 2]) @ gt[i], ODOM_SIGMAS) for i in range(2, len(gt))]
    assert graph.add_edges(extra) == len(extra) and graph.num_extra_edges == len(extra)
    assert _position_errors_m(graph, gt).max() < 0.75 * _position_errors_m(plain, gt).max()
    graph.write_g2o(tmp_path / "g.g2o")
    assert (tmp_path / "g.g2o").read_text().count("EDGE_SE3:QUAT") == (len(gt) - 1) + len(extra)
    assert graph.add_edges([]) == 0
    with pytest.raises(ValueError, match="not in the graph"):
        graph.add_edges([OdometryEdge(0, 99, np.eye(4), ODOM_SIGMAS)])


def test_edges_taken_out_again_leave_the_graph_as_without_them(tmp_path) -> None:
    """PoseGraph.replace_edges (slam/pipeline/doubt.py): a tight extra edge that is 10 cm wrong
    and a tight odometry edge that is 8 cm wrong pull the chain; taken out (the odometry edge
    replaced by the loose one it had replaced), the poses are those of a graph never given them,
    and the g2o file, the edge pairs and the extra-edge count no longer hold them."""
    gt = _square()
    tight = np.full(6, 0.001)
    wrong_extra = OdometryEdge(4, 6, np.linalg.inv(gt[4]) @ gt[6] @ _T(t=(0.10, 0.0, 0.0)), tight)
    sparse = OdometryEdge(9, 10, np.linalg.inv(gt[9]) @ gt[10], ODOM_SIGMAS)
    dense = OdometryEdge(9, 10, sparse.T_from_to @ _T(t=(0.0, 0.08, 0.0)), tight)

    def build(odometry_9_10: OdometryEdge) -> PoseGraph:
        graph = PoseGraph(load_config().backend)
        graph.add_keyframe(0, gt[0], None)
        for i in range(1, len(gt)):
            edge = odometry_9_10 if i == 10 else OdometryEdge(i - 1, i, np.linalg.inv(gt[i - 1]) @ gt[i], ODOM_SIGMAS)
            graph.add_keyframe(i, gt[i], edge)
        return graph

    reference = build(sparse)
    reference.optimise()
    graph = build(dense)
    assert graph.add_edges([wrong_extra]) == 1 and graph.num_extra_edges == 1
    assert _position_errors_m(graph, gt).max() > 0.05
    unrelated = OdometryEdge(2, 3, np.eye(4), ODOM_SIGMAS)  # no such factor: not found, nothing changes
    removed = graph.replace_edges([wrong_extra, dense, unrelated], [sparse])
    assert len(removed) == 2 and removed[0] is wrong_extra and removed[1] is dense
    assert _position_errors_m(graph, gt).max() < 1e-6
    for k, T in reference.poses().items():
        assert np.allclose(graph.pose(k), T, atol=1e-6)
    assert graph.num_extra_edges == 0 and not graph.has_edge(4, 6) and graph.has_edge(9, 10)
    assert sorted(graph.edge_pairs()) == sorted(reference.edge_pairs())
    graph.write_g2o(tmp_path / "g.g2o")
    assert (tmp_path / "g.g2o").read_text().count("EDGE_SE3:QUAT") == len(gt) - 1
    assert graph.replace_edges([wrong_extra]) == []  # gone already
    graph.add_keyframe(len(gt), gt[1], OdometryEdge(len(gt) - 1, len(gt), np.linalg.inv(gt[-1]) @ gt[1], ODOM_SIGMAS))
    assert np.allclose(graph.pose(len(gt)), gt[1], atol=1e-6)  # iSAM2 goes on from the re-seeded graph


def _two_segments(offset: np.ndarray) -> tuple[PoseGraph, list[np.ndarray]]:
    """The square walked in two map segments: keyframes 0-7 and 8-16, the second started (as
    after a kidnap) with a prior at a wrong pose: its true pose composed with `offset`."""
    gt = _square()
    graph = PoseGraph(load_config().backend)
    graph.add_keyframe(0, gt[0], None)
    for i in range(1, len(gt)):
        rel = np.linalg.inv(gt[i - 1]) @ gt[i]
        if i == 8:
            graph.add_keyframe(i, offset @ gt[i], None, new_segment=True)
        else:
            graph.add_keyframe(i, gt[i], OdometryEdge(i - 1, i, rel, ODOM_SIGMAS))
    return graph, gt


def test_segments_merge_after_two_agreeing_loops() -> None:
    offset = _T(0.8, (1.5, 0.2, -0.7))
    graph, gt = _two_segments(offset)
    assert graph.segments() == {0: list(range(8)), 8: list(range(8, 17))}
    # an edge across unjoined segments (covisibility) is never added
    assert graph.add_edges([OdometryEdge(7, 8, np.linalg.inv(gt[7]) @ gt[8], ODOM_SIGMAS)]) == 0
    first = graph.add_loop(_true_loop(gt))  # 16 -> 0
    assert not first.accepted and first.merge_pending
    assert np.allclose(graph.pose(16), offset @ gt[16])  # held: nothing moved
    second = graph.add_loop(LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100))
    assert second.accepted and second.confirms == (16, 0)
    assert graph.segments() == {0: list(range(17))}
    assert graph.num_loops_accepted == 2 and graph.num_loops_rejected == 0
    assert _position_errors_m(graph, gt).max() < 1e-3  # the second segment moved into the first's frame
    assert graph.merges[0]["kept_segment"] == 0 and graph.merges[0]["keyframes_moved"] == 9


def test_segment_merge_needs_agreement() -> None:
    """A false loop between segments is held, a true one that disagrees with it replaces it,
    and a second true one then merges: the false alignment never touches the graph."""
    offset = _T(-0.5, (0.4, 0.0, 2.0))
    graph, gt = _two_segments(offset)
    false = LoopConstraint(14, 3, _T(0.3, (0.4, 0.0, 0.2)), LOOP_SIGMAS, 0.9, 100)
    assert graph.add_loop(false).merge_pending
    d = graph.add_loop(_true_loop(gt))
    assert not d.accepted and d.merge_pending and "disagrees" in d.reason
    d = graph.add_loop(LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100))
    assert d.accepted and d.confirms == (16, 0)
    assert _position_errors_m(graph, gt).max() < 1e-3
    assert graph.num_loops_accepted == 2 and graph.num_loops_rejected == 1


def test_landmarks_of_a_merged_segment_move_with_it() -> None:
    offset = _T(0.8, (1.5, 0.2, -0.7))
    graph, gt = _two_segments(offset)
    p_world = np.array([0.5, 0.3, 1.5])
    for lm, kfs in ((0, (1, 2)), (1, (10, 11))):
        graph.add_landmark(lm, p_world if lm == 0 else offset[:3, :3] @ p_world + offset[:3, 3])
        for k in kfs:
            T = gt[k] if k < 8 else offset @ gt[k]
            p_cam = np.linalg.inv(T)[:3, :3] @ (p_world if lm == 0 else offset[:3, :3] @ p_world + offset[:3, 3]) + np.linalg.inv(T)[:3, 3]
            graph.add_landmark_observation(k, lm, p_cam, np.full(3, 0.02))
    graph.merge_landmarks(0, 1)  # before the segments are joined: refused, nothing linked
    assert graph.num_cross_segment_landmark_links_skipped == 1 and len(graph.landmark_positions()) == 2
    graph.add_loop(_true_loop(gt))
    assert graph.add_loop(LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100)).accepted
    pos = graph.landmark_positions()
    assert np.linalg.norm(pos[1] - p_world) < 1e-3 and np.linalg.norm(pos[0] - p_world) < 1e-3
    graph.merge_landmarks(0, 1)  # now one map: the duplicate merges
    assert list(graph.landmark_positions()) == [0]


def test_a_duplicate_merged_inside_a_segment_moves_with_it() -> None:
    """Two landmarks of the second segment merged before the segments join: the merged-away
    one stays a graph variable (its factors stay) and moves with the segment at the merge."""
    offset = _T(0.8, (1.5, 0.2, -0.7))
    graph, gt = _two_segments(offset)
    p_world = np.array([0.5, 0.3, 1.5])
    p_seg = offset[:3, :3] @ p_world + offset[:3, 3]
    for lm, kfs in ((0, (10, 11)), (1, (12, 13))):
        graph.add_landmark(lm, p_seg)
        for k in kfs:
            T_cam_world = np.linalg.inv(offset @ gt[k])
            graph.add_landmark_observation(k, lm, T_cam_world[:3, :3] @ p_seg + T_cam_world[:3, 3], np.full(3, 0.02))
    graph.merge_landmarks(0, 1)
    assert list(graph.landmark_positions()) == [0]
    graph.add_loop(_true_loop(gt))
    assert graph.add_loop(LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100)).accepted
    assert np.linalg.norm(graph.landmark_positions()[0] - p_world) < 1e-3
    assert _position_errors_m(graph, gt).max() < 1e-3


def test_segment_merge_is_bounded_by_where_tracking_was_lost() -> None:
    """A new segment remembers where tracking was lost and how far the camera can have gone
    since: two agreeing loops that would put its start farther (a look-alike room) are refused."""
    gt = _square()
    for bound_m, merges in ((0.3, 0), (5.0, 1)):
        graph = PoseGraph(load_config().backend)
        graph.add_keyframe(0, gt[0], None)
        for i in range(1, len(gt)):
            rel = np.linalg.inv(gt[i - 1]) @ gt[i]
            if i == 8:  # lost after keyframe 7; the segment starts 0.5 m on (1 keyframe step)
                graph.add_keyframe(i, gt[7], None, new_segment=True, lost_from=(7, np.eye(4)), max_offset_m=bound_m)
            else:
                graph.add_keyframe(i, gt[i], OdometryEdge(i - 1, i, rel, ODOM_SIGMAS))
        graph.add_loop(_true_loop(gt))
        d = graph.add_loop(LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100))
        assert len(graph.merges) == merges and d.accepted == bool(merges)
        if not merges:
            assert "where tracking was lost" in d.reason and len(graph.segments()) == 2


def test_a_loop_that_fits_the_estimate_enters_incrementally() -> None:
    """After the first loop removed the drift, a second true loop fits the estimate: it is
    accepted without the trial optimisation, and the poses stay where the batch path puts them."""
    gt = _square()
    graph = _drifting_graph(gt, relinearize_threshold=0.01)
    assert graph.add_loop(_true_loop(gt)).accepted
    second = LoopConstraint(15, 1, np.linalg.inv(gt[1]) @ gt[15], LOOP_SIGMAS, 0.9, 100)
    d = graph.add_loop(second)
    assert d.accepted and "fits the current estimate" in d.reason and d.residual_chi2 <= d.gate_chi2
    assert np.isnan(d.innovation_chi2)  # its upper bound, the residual, passed: no joint marginal
    # the incremental update lands where a batch optimisation of the same factors does, within
    # iSAM2's relinearisation threshold (it keeps linearisation points that moved less)
    batch = gtsam.LevenbergMarquardtOptimizer(graph._graph, graph._estimate).optimize()
    tol = 0.01  # the relinearisation threshold above, m
    for k in range(len(gt)):
        assert np.linalg.norm(batch.atPose3(gtsam.symbol_shorthand.X(k)).translation() - graph.pose(k)[:3, 3]) < tol
    assert graph.num_loops_accepted == 2


def test_poses_are_fresh_after_every_update_and_a_copy() -> None:
    """The estimate is computed lazily: single poses straight from iSAM2, the whole set cached
    until the next update. Either way what comes back is the current estimate."""
    gt = _square()
    graph = _drifting_graph(gt)
    before = graph.poses()
    assert np.allclose(before[16], graph.pose(16))
    before.pop(16)
    assert 16 in graph.poses()  # the caller's dict is its own
    assert graph.add_loop(_true_loop(gt)).accepted
    after = graph.poses()
    assert np.linalg.norm(after[16][:3, 3] - gt[16][:3, 3]) < 0.01  # the loop's correction shows
    assert np.allclose(after[8], graph.pose(8))
    graph.add_keyframe(17, gt[16], OdometryEdge(16, 17, np.eye(4), ODOM_SIGMAS))
    assert np.allclose(graph.poses()[17], graph.pose(16)) and graph.has_keyframe(17) and not graph.has_keyframe(18)

