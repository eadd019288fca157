"""Long checks, deselected by default (``pytest -m slow``; ``benchmarks/run_slow_checks.sh``).

They repeat claims of the default suite at full size: the full Section 3 protocol through the
CLI, and the map certificate on grids large enough for the multigrid hierarchy to be deep.
"""

import json

import numpy as np
import pytest

import planners
from pda_net.cli import main

pytestmark = pytest.mark.slow


def test_full_section3_reproduction_shows_the_claims(tmp_path):
    path = tmp_path / "section3.json"
    assert main(["reproduce", "all", "--quiet", "--no-progress", "--out", str(tmp_path),
                 "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    cases = data["bioreactor"]["cases"]
    for name in ("ideal", "imperfect_feedback"):
        assert np.max(np.abs(cases[name]["final_error_percent"])) < 0.1, name
    # without feedback the wrong model's own fixed point stays far from the set point
    assert np.max(np.abs(cases["imperfect_no_feedback"]["final_error_percent"])) > 1.0
    for run in data["arm"]["runs"]:
        if run["gains"] == "project" and run["controller"] == "sds":
            assert run["reached"] and run["final_error"] <= 1e-3
        if run["gains"] == "project" and run["controller"] == "computed_torque":
            assert run["final_error"] > 1e-2
    assert abs(data["lambda_sweep"]["fitted_slope"] + 1.0) < 0.1


@pytest.mark.parametrize("size", [255, 511])
def test_certificate_on_large_mazes(size):
    blocked = planners.dfs_maze(size, seed=size)
    free = np.argwhere(~blocked)
    graph = planners.GridGraph(blocked.shape)
    plant, goal = graph.index(tuple(free[0])), graph.index(tuple(free[-1]))
    result = planners.solve_activity(graph, plant, goal, blocked.ravel(), rtol=1e-8)
    assert result.status == "converged" and result.residual <= 1e-8
    certificate = planners.certify_map(graph, result)
    # a perfect maze connects every pair of cells: the descent must reach the goal, with no
    # local minimum anywhere in free space
    assert certificate.bfs_reachable and certificate.descent_reached
    assert certificate.ok, certificate.message
