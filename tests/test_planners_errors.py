"""Front doors reject bad input with the argument's name: input -> exception, message."""

import numpy as np
import pytest

from planners import (
    Graph,
    GridGraph,
    OnlinePlanner,
    descent_path,
    relax,
    solve_activity,
    speed_field,
    streamline,
)

GRID = GridGraph((6, 7))
N = GRID.n_nodes
WALL = np.zeros(N, dtype=bool)
WALL[10] = True
POS = np.zeros((3, 2))


def _planner_without_goal():
    p = OnlinePlanner(GRID)
    p.set_source(0)
    return p.update()


def _streamline(**options):
    result = solve_activity(GRID, 0, N - 1)
    return streamline(speed_field(GRID, result), GRID.positions[0], result=result, **options)


def _planner_bad_cycles():
    p = OnlinePlanner(GRID)
    p.set_source(0)
    p.set_sink(1)
    return p.update(max_cycles=0)


def _planner_budget(budget):
    p = OnlinePlanner(GRID)
    p.set_source(0)
    p.set_sink(1)
    return p.update(time_budget=budget)


CASES = {
    # graphs
    "positions-nan": (lambda: Graph([[0, np.nan]], []), ValueError, "positions"),
    "edges-shape": (lambda: Graph(POS, [[0, 1, 2]]), ValueError, "edges"),
    "edges-range": (lambda: Graph(POS, [[0, 3]]), ValueError, "edges must index"),
    "edges-float": (lambda: Graph(POS, [[0.5, 1]]), TypeError, "edges"),
    "self-loop": (lambda: Graph(POS, [[1, 1]]), ValueError, "self loops"),
    "conductance-sign": (lambda: Graph(POS, [[0, 1]], [-1.0]), ValueError, "conductance"),
    "conductance-subnormal": (
        lambda: Graph(POS, [[0, 1], [1, 2]], [1e-310, 1.0]),
        ValueError,
        "conductance must be at least 2.225e-308",
    ),
    "conductance-total": (
        lambda: Graph(POS, [[0, 1], [1, 2]], [1e308, 1e308]),
        ValueError,
        "conductance must sum to at most",
    ),
    "conductance-shape": (lambda: Graph(POS, [[0, 1]], [1.0, 2.0]), ValueError, "conductance"),
    "neighbors-index": (lambda: GRID.neighbors(N), ValueError, "i must be"),
    "grid-shape": (lambda: GridGraph((4, 0)), ValueError, "shape"),
    "grid-spacing": (lambda: GridGraph((4, 4), spacing=-1.0), ValueError, "spacing"),
    "grid-shape-fraction": (lambda: GridGraph((5.5, 5)), TypeError, "shape"),
    "grid-shape-ragged": (lambda: GridGraph([[3, 4], [5]]), TypeError, "shape must be"),
    "grid-spacing-overflow": (
        lambda: GridGraph((4, 4, 4), spacing=(1e200, 1e200, 1e-10)),
        ValueError,
        "spacing .* must sum to at most",
    ),
    "grid-spacing-subnormal": (
        lambda: GridGraph((4, 4, 4), spacing=1e-310),
        ValueError,
        "spacing .* must be at least",
    ),
    "grid-periodic-short": (lambda: GridGraph((2, 4), periodic=True), ValueError, "periodic"),
    "grid-periodic-type": (lambda: GridGraph((4, 4), periodic=[1, 0]), TypeError, "periodic"),
    "cell-range": (lambda: GRID.index([6, 0]), ValueError, "cell"),
    "cell-type": (lambda: GRID.index([0.5, 1.0]), TypeError, "cell"),
    "locate-outside": (lambda: GRID.locate([10.0, 1.0]), ValueError, "points"),
    "locate-shape": (lambda: GRID.locate([1.0, 1.0, 1.0]), ValueError, "points"),
    # solve_activity
    "graph-type": (lambda: solve_activity(np.eye(3), 0, 1), TypeError, "graph"),
    "source-range": (lambda: solve_activity(GRID, N, 1), ValueError, "source"),
    "sink-range": (lambda: solve_activity(GRID, 0, -1), ValueError, "sink"),
    "source-type": (lambda: solve_activity(GRID, "a", 1), TypeError, "source"),
    "source-bool": (lambda: solve_activity(GRID, True, 1), TypeError, "source"),
    "source-negative": (lambda: solve_activity(GRID, -np.ones(N), 1), ValueError, "source weights"),
    "source-zero": (lambda: solve_activity(GRID, np.zeros(N), 1), ValueError, "positive total"),
    "weights-shape": (lambda: solve_activity(GRID, np.ones(3) / 3, 1), ValueError, "source"),
    "source-blocked": (lambda: solve_activity(GRID, 10, 1, WALL), ValueError, "source node 10"),
    "sink-blocked": (lambda: solve_activity(GRID, 0, 10, WALL), ValueError, "sink node 10"),
    "no-free-node": (
        lambda: solve_activity(GRID, 0, 1, np.ones(N, bool)),
        ValueError,
        "no free nodes",
    ),
    "blocked-shape": (lambda: solve_activity(GRID, 0, 1, np.zeros(5, bool)), ValueError, "blocked"),
    "blocked-dtype": (lambda: solve_activity(GRID, 0, 1, np.full(N, 0.5)), TypeError, "blocked"),
    "method-name": (lambda: solve_activity(GRID, 0, 1, method="sor"), ValueError, "method"),
    "method-type": (lambda: solve_activity(GRID, 0, 1, method=3), TypeError, "method"),
    "method-graph": (
        lambda: solve_activity(Graph(POS, [[0, 1]]), 0, 1, method="multigrid"),
        ValueError,
        "does not support",
    ),
    "boundary": (lambda: solve_activity(GRID, 0, 1, boundary="robin"), ValueError, "boundary"),
    "rtol": (lambda: solve_activity(GRID, 0, 1, rtol=0.0), ValueError, "rtol"),
    "rtol-type": (lambda: solve_activity(GRID, 0, 1, rtol="x"), TypeError, "rtol"),
    "max-iter": (lambda: solve_activity(GRID, 0, 1, max_iter=0), ValueError, "max_iter"),
    "time-budget": (lambda: solve_activity(GRID, 0, 1, time_budget=-1), ValueError, "time_budget"),
    "time-budget-type": (
        lambda: solve_activity(GRID, 0, 1, time_budget="1"),
        TypeError,
        "time_budget",
    ),
    "initial-shape": (
        lambda: solve_activity(GRID, 0, 1, initial=np.zeros(3)),
        ValueError,
        "initial",
    ),
    "initial-nan": (
        lambda: solve_activity(GRID, 0, 1, initial=np.full(N, np.nan)),
        ValueError,
        "initial",
    ),
    "grid-too-large": (
        lambda: solve_activity(GridGraph((100_000, 100_000, 100)), 0, 1),
        MemoryError,
        "graph",
    ),
    "positions-too-large": (lambda: GridGraph((10**6, 10**6)).positions, MemoryError, "graph"),
    # speed fields and paths
    "speed-eps-nan": (
        lambda: speed_field(GRID, solve_activity(GRID, 0, 1), eps=np.nan),
        ValueError,
        "eps",
    ),
    "speed-eps-type": (
        lambda: speed_field(GRID, solve_activity(GRID, 0, 1), eps="x"),
        TypeError,
        "eps",
    ),
    "speed-max-speed-type": (
        lambda: speed_field(GRID, solve_activity(GRID, 0, 1), max_speed="x"),
        TypeError,
        "max_speed must be a real number",
    ),
    "descent-tolerance-nan": (
        lambda: descent_path(GRID, solve_activity(GRID, 0, 1), tolerance=np.nan),
        ValueError,
        "tolerance",
    ),
    "streamline-goal-range": (lambda: _streamline(goal=10**6), ValueError, "goal node index"),
    "streamline-goal-type": (lambda: _streamline(goal="x"), TypeError, "goal"),
    "streamline-step-inf": (lambda: _streamline(step=np.inf), ValueError, "step"),
    "streamline-step-overflow": (
        lambda: _streamline(step=1e160),
        ValueError,
        "step must be at most",
    ),
    "streamline-stall-nan": (
        lambda: _streamline(stall_tolerance=np.nan),
        ValueError,
        "stall_tolerance",
    ),
    # relax
    "relax-rate": (lambda: relax(GRID, 0, 1, rate=0.3), ValueError, "rate"),
    "relax-steps": (lambda: relax(GRID, 0, 1, steps=-1), ValueError, "steps"),
    "relax-blocked-source": (lambda: relax(GRID, 10, 1, WALL), ValueError, "source node"),
    # online planner
    "online-not-set": (_planner_without_goal, ValueError, "set_sink"),
    "online-cycles": (_planner_bad_cycles, ValueError, "max_cycles"),
    "online-rtol": (lambda: OnlinePlanner(GRID, rtol=2.0), ValueError, "rtol"),
    "online-rtol-type": (lambda: OnlinePlanner(GRID, rtol="x"), TypeError, "rtol"),
    "online-budget-type": (lambda: _planner_budget("1"), TypeError, "time_budget"),
    "online-boundary": (lambda: OnlinePlanner(GRID, boundary="x"), ValueError, "boundary"),
    "online-blocked": (lambda: OnlinePlanner(GRID).set_blocked(np.zeros(3)), ValueError, "blocked"),
    "online-source": (lambda: OnlinePlanner(GRID).set_source(N + 1), ValueError, "source"),
}


@pytest.mark.parametrize("call, exc, fragment", CASES.values(), ids=CASES.keys())
def test_bad_input_is_rejected_with_a_clear_message(call, exc, fragment):
    with pytest.raises(exc, match=fragment):
        call()


def test_online_planner_refuses_plant_inside_a_new_obstacle():
    p = OnlinePlanner(GRID)
    p.set_source(10)
    p.set_sink(1)
    p.set_blocked(WALL)
    with pytest.raises(ValueError, match="source node 10"):
        p.update()
