"""``pda-net plan``: plan a path by activity spreading on a 2-D map.

The map comes from an image (``--map PNG``: dark pixels are obstacles) or is generated
(``--maze SIZE`` or ``--random-blocks SIZE``, seeded by ``--seed``). Start and goal are cells
``ROW COL``. The plan is the steepest descent of the equilibrium activity map (unit inflow at
the start, or with ``--inflow free`` spread over every free cell; unit outflow at the goal);
the baseline is Dijkstra's shortest path on the same 4-connected grid. ``--out`` writes a
figure (activity map, speed field, both paths) and ``--json`` the numbers::

    {"reachable": bool, "path": [[row, col], ...], "path_length": float,
     "shortest_length": float, "solve_seconds": float, "iterations": int, "residual": float}

When the goal cannot be reached, ``path`` is ``[]`` and both lengths are ``null`` (JSON has
no infinity). Exit code 0 for a finished plan (reachable or not), 1 when the goal is reachable
but the descent does not get there (``path`` ``[]``, ``path_length`` ``null``; this happens
with ``--boundary dirichlet`` in mazes, whose map is flat to round-off far from the goal),
2 for bad arguments.
"""

from __future__ import annotations

import json
import sys


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE

    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--map", metavar="PNG", help="map image; dark pixels are obstacles")
    source.add_argument("--maze", metavar="SIZE", type=int,
                        help="generate a SIZE x SIZE maze (a dfs maze's cells are then "
                             "widened by --corridor: SIZE*CORRIDOR cells on a side)")
    source.add_argument("--random-blocks", metavar="SIZE", type=int,
                        help="generate a SIZE x SIZE field of random rectangular obstacles")
    parser.add_argument("--maze-kind", choices=("dfs", "serpentine"), default="dfs",
                        help="maze generator (default: dfs, a random perfect maze)")
    parser.add_argument("--corridor", type=int, default=1,
                        help="maze corridor width in cells (default: 1; a serpentine's walls "
                             "are as thick)")
    parser.add_argument("--density", type=float, default=0.25,
                        help="obstacle fraction of --random-blocks (default: 0.25)")
    parser.add_argument("--threshold", type=float, default=0.5,
                        help="luminance below which a --map pixel is an obstacle (default: 0.5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generators (default: 0)")
    parser.add_argument("--start", nargs=2, type=int, metavar=("ROW", "COL"),
                        help="start cell (default: the first free cell in row-major order)")
    parser.add_argument("--goal", nargs=2, type=int, metavar=("ROW", "COL"),
                        help="goal cell (default: the last free cell in row-major order)")
    parser.add_argument("--inflow", choices=("start", "free"), default="start",
                        help="where the unit inflow enters: the start cell (the paper; "
                             "default) or spread over every free cell (one map for every "
                             "start, see planners.solve_activity)")
    parser.add_argument("--boundary", choices=("neumann", "dirichlet"), default="neumann",
                        help="obstacle boundary condition (default: neumann, as in the paper)")
    parser.add_argument("--method", default="auto", help="equilibrium solver (default: auto)")
    parser.add_argument("--rtol", type=float, default=1e-8,
                        help="relative residual of the solve (default: 1e-8)")
    parser.add_argument("--out", metavar="FIG.png",
                        help=f"write a figure of the plan ({FILE_RULE})")
    parser.add_argument("--field", choices=("quiver", "streamplot"), default="quiver",
                        help="how the figure draws the speed field (default: quiver)")
    parser.add_argument("--json", metavar="FILE", help=f"write the numbers as JSON ({FILE_RULE})")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def _build_map(args):
    from planners import dfs_maze, load_map, random_blocks, serpentine_maze

    if args.map is not None:
        return load_map(args.map, threshold=args.threshold)
    size = args.maze if args.maze is not None else args.random_blocks
    if size < 3:
        raise ValueError(f"map SIZE must be at least 3, got {size}")
    if args.maze is not None and args.corridor < 1:
        raise ValueError(f"--corridor must be at least 1, got {args.corridor}")
    # refuse a map the solver could not hold before spending minutes generating it (a dfs
    # maze repeats each of its SIZE x SIZE cells CORRIDOR times along both axes)
    from planners import GridGraph
    from planners._solve import check_graph

    widened = args.maze is not None and args.maze_kind == "dfs"
    side = size * args.corridor if widened else size
    check_graph(GridGraph((side, side)))
    if args.maze is not None:
        if args.maze_kind == "serpentine":
            return serpentine_maze(size, corridor=args.corridor, wall=args.corridor)
        return dfs_maze(size, seed=args.seed, corridor=args.corridor)
    keep = [tuple(c) for c in (args.start, args.goal) if c is not None]
    keep = [c for c in keep if 0 <= c[0] < size and 0 <= c[1] < size]
    return random_blocks(size, density=args.density, seed=args.seed, keep_free=keep, margin=1)


def _cell(blocked, cell, name, default):
    import numpy as np

    rows, cols = blocked.shape
    if cell is None:
        free = np.argwhere(~blocked)
        if free.size == 0:
            raise ValueError("the map has no free cell")
        return tuple(int(x) for x in free[default])
    row, col = cell
    if not (0 <= row < rows and 0 <= col < cols):
        raise ValueError(f"--{name} {row} {col} is outside the map of {rows} rows x {cols} columns")
    if blocked[row, col]:
        raise ValueError(f"--{name} {row} {col} lies in an obstacle")
    return (int(row), int(col))


def run(args):
    import numpy as np

    import planners
    from pda_net.cli._paths import check_output_file

    if not 0 < args.rtol < 1:
        raise ValueError(f"--rtol must be in (0, 1), got {args.rtol}")
    if args.out is not None:
        check_output_file(args.out, "--out")
    if args.json is not None:
        check_output_file(args.json, "--json")
    blocked = _build_map(args)
    start = _cell(blocked, args.start, "start", 0)
    goal = _cell(blocked, args.goal, "goal", -1)
    if start == goal:
        raise ValueError("--start and --goal are the same cell")

    graph = planners.GridGraph(blocked.shape)
    start_node = graph.index(np.array(start))
    goal_node = graph.index(np.array(goal))
    source = start_node if args.inflow == "start" else "free"
    result = planners.solve_activity(graph, source, goal_node, blocked,
                                     method=args.method, boundary=args.boundary, rtol=args.rtol)
    shortest = planners.shortest_path(graph, start_node, goal_node, blocked)
    path = planners.descent_path(graph, result, start_node)
    reached = path.reached
    report = {
        "reachable": bool(result.reachable),
        "path": graph.cell(path.nodes).tolist() if reached else [],
        "path_length": float(path.length) if reached else None,
        "shortest_length": float(shortest.length) if shortest.reachable else None,
        "solve_seconds": float(result.seconds),
        "iterations": int(result.iterations),
        "residual": float(result.residual),
    }
    if args.json is not None:
        with open(args.json, "w") as handle:
            # dumps, not dump: only the one-shot encoder is the C one (a 1001^2 maze's path,
            # 78 000 cells: 0.47 s in json.dump's Python encoder)
            handle.write(json.dumps(report))
            handle.write("\n")
    if args.out is not None:
        _figure(graph, result, path, shortest, args)
    if not args.quiet:
        print(f"map {blocked.shape[0]}x{blocked.shape[1]}, {int(blocked.sum())} obstacle cells; "
              f"start {start}, goal {goal}")
        print(f"solve: {result.method}, {result.status}, {result.iterations} iterations, "
              f"residual {result.residual:.2e}, {result.seconds:.3f} s")
        if reached:
            print(f"harmonic path length {path.length:.1f}, shortest {shortest.length:.1f}, "
                  f"ratio {path.length / shortest.length:.3f}")
        else:
            print(f"no path: {path.message}")
    if result.reachable and not reached:
        print(f"pda-net plan: descent failed on a reachable goal: {path.message}", file=sys.stderr)
        return 1
    return 0


#: the figure integrates a streamline (planners.streamline: RK4 in one compiled call on a grid,
#: ~3 us per cell of path, 0.4 s for the 63 505 cells of a 1001^2 serpentine of corridor 8 and
#: 1.6 s for the 502 001 of corridor 1) only for descent paths up to this many cells
STREAMLINE_MAX_CELLS = 1_000_000


def _figure(graph, result, path, shortest, args):
    import matplotlib

    import planners

    paths, labels = [], []
    field = None
    if result.reachable and path.reached:
        field = planners.speed_field(graph, result)
        paths.append(path)
        labels.append(f"activity descent ({path.length:.0f})")
        nodes = shortest.nodes
        paths.append(planners.Path(graph.positions[nodes], nodes, "reached", "", shortest.length,
                                   "dijkstra"))
        labels.append(f"Dijkstra shortest ({shortest.length:.0f})")
        if len(path.nodes) <= STREAMLINE_MAX_CELLS:
            line = planners.streamline(field, graph.positions[path.nodes[0]], result=result,
                                       max_length=4.0 * max(path.length, 1.0))
            if line.reached:
                paths.append(line)
                labels.append(f"streamline ({line.length:.0f})")
        elif not args.quiet:
            print(f"figure: no streamline for a path of {len(path.nodes)} cells (more than "
                  f"{STREAMLINE_MAX_CELLS}: the RK4 integration takes ~3 us per cell and a "
                  "point every quarter cell); the descent path is drawn")
    title = "pda-net plan" + ("" if result.reachable else ": goal unreachable")
    figure = planners.plot_plan(graph, result, field=field, paths=paths, labels=labels,
                                title=title, kind=args.field)
    figure.savefig(args.out, dpi=120, bbox_inches="tight")
    matplotlib.pyplot.close(figure)
