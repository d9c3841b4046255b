"""Writing the pose graph as g2o (`PoseGraph.write_g2o`)."""

from __future__ import annotations

from pathlib import Path

import gtsam
from gtsam.symbol_shorthand import X

from slam.atomic_files import write_atomic


class G2oWriter:
    """The g2o part of `backend.graph.PoseGraph` (its state lives there)."""

    def write_g2o(self, path: str | Path) -> None:
        """Write the graph with GTSAM's g2o writer (atomically): one VERTEX_SE3:QUAT per keyframe
        with its keyframe id as vertex id, one EDGE_SE3:QUAT per odometry edge and accepted loop
        (Gaussian information; g2o has no robust kernels and GTSAM's writer skips the prior)."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for k in self._kf_ids:
            values.insert(k, self._estimate.atPose3(X(k)))
        for a, b, measured, sigmas in self._edges:
            graph.add(gtsam.BetweenFactorPose3(a, b, measured, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
        write_atomic(path, lambda tmp: gtsam.writeG2o(graph, values, str(tmp)))
