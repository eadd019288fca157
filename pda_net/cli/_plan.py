"""``pda-net plan``: plan a path by activity spreading on a 2-D map.

The map comes from an image (``--map PNG``: dark pixels are obstacles) or is generated
(``--maze SIZE`` or ``--random-blocks SIZE``, seeded by ``--seed``). Start and goal are cells
``ROW COL``. The plan is the steepest descent of the equilibrium activity map (unit inflow at
the start, or with ``--inflow free`` spread over every free cell; unit outflow at the goal);
the baseline is Dijkstra's shortest path on the same 4-connected grid. ``--out`` writes a
figure (activity map, speed field, both paths; the format is the one its extension names)
and ``--json`` the numbers (``--json -``: to standard output, the report then goes to
standard error)::

    {"reachable": bool, "path": [[row, col], ...], "path_length": float,
     "shortest_length": float, "solve_seconds": float, "iterations": int, "residual": float,
     "compile_seconds": float}

``compile_seconds`` is the time numba spent compiling kernels for the solve, the descent and
the shortest path (a first run's cost: they are cached for the next run, 0 then); most of it
falls inside ``solve_seconds`` on a first run.

When the goal cannot be reached, ``path`` is ``[]`` and both lengths are ``null`` (JSON has
no infinity). Exit code 0 for a finished plan (reachable or not), 1 when the goal is reachable
but the descent does not get there (``path`` ``[]``, ``path_length`` ``null``; this happens
with ``--boundary dirichlet`` in mazes, whose map is flat to round-off far from the goal),
2 for bad arguments. Every option is checked before the map is built: an option that has no
effect on the chosen map source or output (``--threshold`` without ``--map``, ``--density``
without ``--random-blocks``, ``--maze-kind``/``--corridor`` without ``--maze``, ``--seed``
on a PNG map or a serpentine maze, ``--field`` without ``--out``) is an error, as is an
output that cannot be written (see :mod:`pda_net.cli._paths`).
"""

from __future__ import annotations

import json
import os
import sys

# Defaults of the options that apply to one map source or output only. The parser's defaults
# are None so that ``run`` can refuse an option the user gave where it has no effect.
_DEFAULTS = {"maze_kind": "dfs", "corridor": 1, "density": 0.25, "threshold": 0.5, "seed": 0,
             "field": "quiver"}


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE

    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--map", metavar="PNG", help="map image; dark pixels are obstacles")
    source.add_argument("--maze", metavar="SIZE", type=int,
                        help="generate a SIZE x SIZE maze (a dfs maze's cells are then "
                             "widened by --corridor: SIZE*CORRIDOR cells on a side)")
    source.add_argument("--random-blocks", metavar="SIZE", type=int,
                        help="generate a SIZE x SIZE field of random rectangular obstacles")
    parser.add_argument("--maze-kind", choices=("dfs", "serpentine"), default=None,
                        help="--maze generator (default: dfs, a random perfect maze)")
    parser.add_argument("--corridor", type=int, default=None,
                        help="--maze corridor width in cells (default: 1; a serpentine's "
                             "walls are as thick)")
    parser.add_argument("--density", type=float, default=None,
                        help="obstacle fraction of --random-blocks, in [0, 0.9] (default: 0.25)")
    parser.add_argument("--threshold", type=float, default=None,
                        help="luminance below which a --map pixel is an obstacle, in (0, 1) "
                             "(default: 0.5)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the dfs maze and random-blocks generators (default: 0)")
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
    parser.add_argument("--method", default="auto",
                        help="equilibrium solver: auto or a name of planners.SOLVERS "
                             "(default: auto)")
    parser.add_argument("--rtol", type=float, default=1e-8,
                        help="relative residual of the solve (default: 1e-8)")
    parser.add_argument("--out", metavar="FIG.png",
                        help="write a figure of the plan, in the format its extension names "
                             f"({FILE_RULE})")
    parser.add_argument("--field", choices=("quiver", "streamplot"), default=None,
                        help="how the --out figure draws the speed field (default: quiver)")
    parser.add_argument("--json", metavar="FILE",
                        help=f"write the numbers as JSON ('-': standard output, the report "
                             f"then goes to standard error; {FILE_RULE})")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def _resolve(args):
    """Refuse the options given where they have no effect; return ``args`` with defaults.

    Returns a new namespace (``args`` is not modified).
    """
    import argparse

    serpentine = args.maze is not None and args.maze_kind == "serpentine"
    seeded = args.random_blocks is not None or (args.maze is not None and not serpentine)
    unseeded = "a serpentine maze" if serpentine else "a --map image"
    applies = {
        "maze_kind": (args.maze is not None, "is for --maze only"),
        "corridor": (args.maze is not None, "is for --maze only"),
        "density": (args.random_blocks is not None, "is for --random-blocks only"),
        "threshold": (args.map is not None, "is for --map only"),
        "seed": (seeded, f"has no effect on {unseeded} (it seeds the dfs maze and "
                         "--random-blocks)"),
        "field": (args.out is not None, "is for the --out figure only"),
    }
    for key, (ok, why) in applies.items():
        if getattr(args, key) is not None and not ok:
            raise ValueError(f"--{key.replace('_', '-')} {why}")
    return argparse.Namespace(**{**vars(args), **{
        key: value if getattr(args, key) is None else getattr(args, key)
        for key, value in _DEFAULTS.items()}})


def _check_options(args):
    """The checks that need no map: numbers in range, names known, outputs writable."""
    import planners
    from pda_net.cli._paths import check_output_file

    if not 0 < args.rtol < 1:
        raise ValueError(f"--rtol must be in (0, 1), got {args.rtol}")
    if args.method != "auto" and args.method not in planners.SOLVERS:
        raise ValueError(f"--method must be 'auto' or one of {sorted(planners.SOLVERS)}, got "
                         f"{args.method!r}")
    size = args.maze if args.maze is not None else args.random_blocks
    if size is not None and size < 3:
        option = "--maze" if args.maze is not None else "--random-blocks"
        raise ValueError(f"{option} SIZE must be at least 3, got {size}")
    if args.corridor < 1:
        raise ValueError(f"--corridor must be at least 1, got {args.corridor}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    # the ranges planners.random_blocks and planners.load_map accept, checked here to name
    # the option (and before a large map is generated)
    if not 0.0 <= args.density <= 0.9:
        raise ValueError(f"--density must be in [0, 0.9], got {args.density}")
    if not 0.0 < args.threshold < 1.0:
        raise ValueError(f"--threshold must be in (0, 1), got {args.threshold}")
    if args.out is not None:
        check_output_file(args.out, "--out")
        import matplotlib.figure

        formats = matplotlib.figure.Figure().canvas.get_supported_filetypes()
        extension = os.path.splitext(args.out)[1].lstrip(".").lower()
        if extension not in formats:
            raise ValueError(f"--out: the extension of {args.out} names no figure format "
                             f"matplotlib writes; use one of "
                             f"{', '.join('.' + f for f in sorted(formats))}")
    if args.json is not None:
        check_output_file(args.json, "--json", stdout=True)


def _build_map(args):
    from planners import dfs_maze, load_map, random_blocks, serpentine_maze

    if args.map is not None:
        return load_map(args.map, threshold=args.threshold)
    size = args.maze if args.maze is not None else args.random_blocks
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


def _same_cell_error(blocked, args, cell):
    """The error for a start equal to the goal, worded for the cells left to their defaults."""
    if args.start is None and args.goal is None:
        return ValueError(f"the map ({blocked.shape[0]} x {blocked.shape[1]}) has a single free "
                          f"cell, {cell}: a plan needs two (--start and --goal default to the "
                          "first and the last free cell)")
    if args.start is None or args.goal is None:
        given, left = ("goal", "start") if args.start is None else ("start", "goal")
        which = "first" if left == "start" else "last"
        return ValueError(f"--{given} {cell[0]} {cell[1]} is the {which} free cell, the default "
                          f"of --{left}: give --{left} too")
    return ValueError("--start and --goal are the same cell")


def _failure(graph, path):
    """Why the descent has no path, the cell where it stopped given as (row, col)."""
    if path.status == "stuck":
        cell = tuple(int(x) for x in graph.cell(path.nodes[-1]))
        return f"the descent stopped at cell {cell}, which has no strictly lower free neighbour"
    return path.message


def run(args):
    import numpy as np

    import planners
    from pda_jit import CompileTimer

    args = _resolve(args)
    _check_options(args)
    # with --json - the JSON owns standard output; the report goes to standard error (as in
    # pda-net reproduce)
    out = sys.stderr if args.json == "-" else sys.stdout
    blocked = _build_map(args)
    start = _cell(blocked, args.start, "start", 0)
    goal = _cell(blocked, args.goal, "goal", -1)
    if start == goal:
        raise _same_cell_error(blocked, args, start)

    graph = planners.GridGraph(blocked.shape)
    start_node = graph.index(np.array(start))
    goal_node = graph.index(np.array(goal))
    source = start_node if args.inflow == "start" else "free"
    with CompileTimer() as compiling:  # a first run compiles the kernels (cached after)
        result = planners.solve_activity(graph, source, goal_node, blocked, method=args.method,
                                         boundary=args.boundary, rtol=args.rtol)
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
        "compile_seconds": float(compiling.seconds),
    }
    if args.json is not None:
        # dumps, not dump: only the one-shot encoder is the C one (a 1001^2 maze's path,
        # 78 000 cells: 0.47 s in json.dump's Python encoder)
        text = json.dumps(report) + "\n"
        if args.json == "-":
            sys.stdout.write(text)
            sys.stdout.flush()
        else:
            with open(args.json, "w") as handle:
                handle.write(text)
    if args.out is not None:
        with compiling:  # the figure's streamline kernel: in the printed total, not the JSON
            _figure(graph, result, path, shortest, args, out)
    if not args.quiet:
        print(f"map {blocked.shape[0]}x{blocked.shape[1]}, {int(blocked.sum())} obstacle cells; "
              f"start {start}, goal {goal}", file=out)
        print(f"solve: {result.method}, {result.status}, {result.iterations} iterations, "
              f"residual {result.residual:.2e}, {result.seconds:.3f} s", file=out)
        if compiling.seconds >= 0.05:
            print(f"compiling numba kernels: {compiling.seconds:.1f} s (a first run's cost: "
                  "they are cached for the next)", file=out)
        if reached:
            print(f"harmonic path length {path.length:.1f}, shortest {shortest.length:.1f}, "
                  f"ratio {path.length / shortest.length:.3f}", file=out)
        elif not result.reachable:
            print(f"no path: {path.message}", file=out)
    if result.reachable and not reached:
        # said once, on standard error, quiet or not
        print(f"pda-net plan: descent failed on a reachable goal: {_failure(graph, path)}",
              file=sys.stderr)
        return 1
    return 0


#: the figure integrates a streamline (planners.streamline: RK4 in one compiled call on a grid,
#: ~3 us per cell of path, 0.4 s for the 63 505 cells of a 1001^2 serpentine of corridor 8 and
#: 1.6 s for the 502 001 of corridor 1) only for descent paths up to this many cells
STREAMLINE_MAX_CELLS = 1_000_000


def _figure(graph, result, path, shortest, args, out):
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
                  "point every quarter cell); the descent path is drawn", file=out)
    title = "pda-net plan" + ("" if result.reachable else ": goal unreachable")
    figure = planners.plot_plan(graph, result, field=field, paths=paths, labels=labels,
                                title=title, kind=args.field)
    figure.savefig(args.out, dpi=120, bbox_inches="tight")
    matplotlib.pyplot.close(figure)
