"""Benchmark of the pda_net geometry learning and of planning on a learned graph.

Table 1: samples per second of geometry + lateral learning (online WTA with the exact grid
winner search, competitive Hebbian lateral learning with ageing, one pass over a stream of
uniform samples) at 100, 1 000 and 10 000 nodes in 2-D and 3-D, side by side with

* MiniSom (``MiniSom.update`` per sample after ``winner``: the online SOM; a Gaussian
  neighbourhood update touches every node, which is what a SOM is),
* scikit-learn's ``MiniBatchKMeans.partial_fit`` (batches of 1024, one OpenMP thread like ours;
  its k-means++ initialisation is excluded from the timing; it is a batch method with
  vectorised distance computations, so it wins at small node counts),

at equal node counts (MiniSom on the most nearly square grid with that many nodes). Ours is
timed on a warm layer (initialised and compiled), so the numbers are steady-state throughput.
Target (issue 4): ≥ 10× MiniSom.

Table 2: planning on a learned 2-D graph of 10 000 nodes (obstacles, plant and goal occupying
nodes): the cold equilibrium solve and the warm re-plan after the plant moves by a fraction of
a node spacing, for each solver method that applies to general graphs.

Run: ``python benchmarks/bench_pda.py [--quick] [--repeat N] [--json FILE]``
(MiniSom, scikit-learn: ``pip install -e .[bench]``).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from pda_net._geometry import GeometryLayer
from pda_net._lateral import LateralConnections


def _single_thread():
    """Limit BLAS/OpenMP pools to one thread (threadpoolctl comes with scikit-learn)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(1)


def _grid_shape(n):
    rows = int(np.floor(np.sqrt(n)))
    while n % rows:
        rows -= 1
    return rows, n // rows


def bench_ours(n, dim, samples, rng):
    X = rng.random((samples, dim))
    layer = GeometryLayer(n, random_state=0)
    lateral = LateralConnections()
    layer.partial_fit(rng.random((max(n, 2000), dim)), lateral=lateral)  # init + compile
    start = time.perf_counter()
    layer.partial_fit(X, lateral=lateral)
    seconds = time.perf_counter() - start
    return samples / seconds


def bench_minisom(n, dim, samples, rng):
    try:
        from minisom import MiniSom
    except ImportError:
        return float("nan")
    rows, cols = _grid_shape(n)
    som = MiniSom(rows, cols, dim, sigma=1.0, learning_rate=0.5, random_seed=0)
    X = rng.random((samples, dim))
    som.random_weights_init(X)
    with _single_thread():  # like ours (NumPy's BLAS pool)
        start = time.perf_counter()
        for t, x in enumerate(X):
            som.update(x, som.winner(x), t, samples)
        seconds = time.perf_counter() - start
    return samples / seconds


def bench_minibatch_kmeans(n, dim, samples, rng):
    try:
        from sklearn.cluster import MiniBatchKMeans
    except ImportError:
        return float("nan")
    batch = 1024
    # One OpenMP thread, like ours: on this shared 2-core machine its default thread pool
    # oversubscribes the cores and runs ~30× slower, which would flatter us.
    with _single_thread():
        km = MiniBatchKMeans(n_clusters=n, batch_size=batch, n_init=1, random_state=0)
        km.partial_fit(rng.random((max(n, batch), dim)))  # k-means++ init, not timed
        X = rng.random((samples, dim))
        start = time.perf_counter()
        for s in range(0, samples, batch):
            km.partial_fit(X[s:s + batch])
        seconds = time.perf_counter() - start
    return samples / seconds


def _best_of(repeat, bench, *args):
    """Best throughput of ``repeat`` runs (the machine is shared: the best run is the one
    least disturbed by other load)."""
    return max(bench(*args) for _ in range(repeat))


def learning_table(quick, rng, repeat=3):
    rows = []
    sizes = (100, 1000) if quick else (100, 1000, 10000)
    for dim in (2, 3):
        for n in sizes:
            ours_samples = 200_000 if not quick else 50_000
            # MiniSom and MiniBatchKMeans cost grows with n: fewer samples keep it to ~seconds
            som_samples = max(200, min(20_000, 2_000_000 // n)) // (4 if quick else 1)
            km_samples = max(4096, min(100_000, 20_000_000 // n)) // (4 if quick else 1)
            ours = _best_of(repeat, bench_ours, n, dim, ours_samples, rng)
            som = _best_of(repeat, bench_minisom, n, dim, som_samples, rng)
            km = _best_of(repeat, bench_minibatch_kmeans, n, dim, km_samples, rng)
            rows.append({"dim": dim, "nodes": n, "ours": ours, "minisom": som,
                         "minibatch_kmeans": km, "vs_minisom": ours / som,
                         "vs_minibatch_kmeans": ours / km})
            print(f"  {dim}-D {n:6d} nodes: ours {ours:11.0f}/s  MiniSom {som:9.0f}/s  "
                  f"MiniBatchKMeans {km:9.0f}/s", flush=True)
    return rows


def planning_table(quick, rng):
    import planners
    from pda_net._occupancy import Ball, Box
    from pda_net._planning import NetworkPlanner

    n = 2000 if quick else 10000
    layer = GeometryLayer(n, random_state=0)
    lateral = LateralConnections()
    t0 = time.perf_counter()
    layer.fit(rng.random((60 * n, 2)), lateral=lateral)
    train = time.perf_counter() - t0
    obstacles = [Box([0.3, 0.0], [0.32, 0.75]), Box([0.6, 0.25], [0.62, 1.0]),
                 Ball([0.8, 0.4], 0.08)]
    rows = []
    methods = [m for m in ("auto", "amg", "direct") if m in planners.SOLVERS or m == "auto"]
    for method in methods:
        # compile the solver's kernels on a small problem first: cold means "no previous
        # map", not "numba compiling"
        small = NetworkPlanner(layer, lateral, method=method)
        small.set_plant([0.1, 0.1]).set_goal([0.2, 0.2]).replan()
        planner = NetworkPlanner(layer, lateral, method=method)
        planner.set_plant([0.1, 0.1]).set_goal([0.9, 0.9]).set_obstacles(obstacles)
        cold = planner.replan()
        # the plant moves by a tenth of a node spacing: the next control tick's re-plan
        planner.set_plant([0.1 + 0.1 * planner.spacing, 0.1])
        warm = planner.replan()
        rows.append({"method": cold.method, "requested": method, "nodes": n,
                     "edges": int(len(lateral.edges_)), "cold_seconds": cold.seconds,
                     "cold_iterations": cold.iterations, "cold_residual": cold.residual,
                     "warm_seconds": warm.seconds, "warm_iterations": warm.iterations,
                     "warm_residual": warm.residual, "train_seconds": train})
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes (CI)")
    parser.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print("geometry + lateral learning, samples per second (one online pass)")
    learning = learning_table(args.quick, rng, args.repeat)
    print()
    header = (f"{'dim':>3} {'nodes':>6} | {'ours':>11} {'MiniSom':>10} {'MBKMeans':>10} | "
              f"{'×MiniSom':>9} {'×MBKMeans':>9}")
    print(header)
    print("-" * len(header))
    for r in learning:
        print(f"{r['dim']:>3} {r['nodes']:>6} | {r['ours']:>11.0f} {r['minisom']:>10.0f} "
              f"{r['minibatch_kmeans']:>10.0f} | {r['vs_minisom']:>9.1f} "
              f"{r['vs_minibatch_kmeans']:>9.1f}")
    print()
    planning = planning_table(args.quick, rng)
    print(f"planning on a learned 2-D graph of {planning[0]['nodes']} nodes, "
          f"{planning[0]['edges']} edges (learned in {planning[0]['train_seconds']:.2f} s)")
    header = (f"{'method':>10} | {'cold s':>8} {'iters':>5} {'resid':>8} | {'warm s':>8} "
              f"{'iters':>5} {'resid':>8} | {'warm/cold':>9}")
    print(header)
    print("-" * len(header))
    for r in planning:
        print(f"{r['requested'] + '→' + r['method']:>10} | {r['cold_seconds']:>8.4f} "
              f"{r['cold_iterations']:>5} {r['cold_residual']:>8.1e} | {r['warm_seconds']:>8.4f} "
              f"{r['warm_iterations']:>5} {r['warm_residual']:>8.1e} | "
              f"{r['warm_seconds'] / r['cold_seconds']:>9.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"learning": learning, "planning": planning}, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
