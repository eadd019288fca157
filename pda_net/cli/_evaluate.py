"""``pda-net evaluate``: a trained network against the analytic model of its plant.

Writes the JSON object ``{"nodes", "edges", "quantization_error", "delaunay_agreement",
"phi_relative_error_median", "phi_relative_error_p90", "sign_proper_fraction"}`` plus
``"details"`` (more numbers of the same evaluation) and ``"learning_curves"`` (the held-out
median/p90 error against the number of samples and of nodes, from networks retrained with the
model's own seed), and with ``--out`` the figures: Â against the true A, and the learning
curves.
"""

from __future__ import annotations

import sys


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE, FOLDER_RULE

    parser.add_argument("model", help="model file written by pda-net train")
    parser.add_argument("--json", required=True,
                        help=f"JSON file to write ('-' for stdout; {FILE_RULE}, or be --out)")
    parser.add_argument("--out", default=None, help=f"folder for the figures ({FOLDER_RULE})")
    parser.add_argument("--plant", choices=("bioreactor", "arm"), default=None,
                        help="the plant (default: the one stored in the model)")
    parser.add_argument("--heldout", type=int, default=2000, help="held-out triples")
    parser.add_argument("--no-curves", action="store_true",
                        help="skip the learning curves (they retrain networks)")
    parser.add_argument("--quick", action="store_true",
                        help="shorter learning curves (fewer, smaller networks)")


def _curve_plan(network, quick):
    """Sample counts and node counts of the learning curves around the model's own size."""
    n_nodes = int(network.n_nodes)
    n_samples = int(network.n_samples_seen_)
    development = network.geometry_samples_
    fractions = (0.25, 0.5, 1.0) if quick else (0.125, 0.25, 0.5, 0.75, 1.0)
    pda_samples = n_samples - development
    sample_counts = sorted({development + max(1, int(round(f * pda_samples)))
                            for f in fractions})
    node_factors = (0.5, 1.0) if quick else (0.25, 0.5, 1.0)
    # Each node count keeps the model's samples; at least 10 PDA samples per node after a
    # development phase of 60 per node, so no network is starved.
    node_counts = sorted({max(8, int(round(f * n_nodes))) for f in node_factors
                          if 70 * max(8, int(round(f * n_nodes))) <= n_samples})
    return sample_counts, node_counts, n_nodes, n_samples


def _plot_network(network, plant, folder):
    """The learned nodes and lateral graph over the plant's space; in 2-D also the activity
    map, the interneurons' speed field and the followed path between two set points."""
    import os

    from pda_net._exploration import ARM_START, ARM_TARGET, BIOREACTOR_SET_POINTS
    from pda_net._plotting_geometry import _pyplot, plot_geometry, plot_planning

    plt = _pyplot()
    if network.geometry_.nodes_.shape[1] == 2:
        planner = network.planner()
        start, goal = (BIOREACTOR_SET_POINTS[0], BIOREACTOR_SET_POINTS[-1]) \
            if plant == "bioreactor" else (ARM_START[:2], ARM_TARGET[:2])
        planner.set_plant(start)
        planner.set_goal(goal)
        planner.replan()
        fig = plot_planning(planner, planner.follow(), axis_labels=plant)
    else:
        fig = plt.figure(figsize=(7, 6))
        ax = plot_geometry(network.geometry_, network.lateral_,
                           ax=fig.add_subplot(projection="3d"))
        ax.set_xlabel("θ1 (rad)")
        ax.set_ylabel("θ2 (rad)")
        ax.set_zlabel("θ3 (rad)")
    fig.suptitle(f"{plant}: the learned geometry layer and its lateral connections")
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path = os.path.join(folder, f"{plant}_network.png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(args) -> int:
    import json
    import os

    from pda_net._evaluation import evaluate_network, learning_curves
    from pda_net._io import load_network
    from pda_net.cli._paths import check_output_file, check_output_folder

    if args.out:
        check_output_folder(args.out, "--out")
    check_output_file(args.json, "--json", stdout=True,
                      created_folders=[args.out] if args.out else [])
    network = load_network(args.model)
    state = network.training_state_ or {}
    stored = state.get("plant")
    if args.plant is not None and stored is not None and args.plant != stored:
        raise ValueError(f"--plant {args.plant} conflicts with the model {args.model}, which "
                         f"was trained on the {stored} (leave --plant out to use the stored "
                         "plant)")
    plant = args.plant or stored
    if plant not in ("bioreactor", "arm"):
        raise ValueError("the model does not say which plant it learned: pass --plant")
    if args.heldout < 10:
        raise ValueError(f"--heldout must be >= 10, got {args.heldout}")
    if network.phase_ != "pda":
        raise ValueError(f"{args.model}: the network is still in its development phase "
                         f"({network.n_samples_seen_} samples); train it further first")
    # a model without a stored plant: its state dimension still tells the plants apart
    dim = 2 if plant == "bioreactor" else 3
    if network.state_dim != dim:
        raise ValueError(f"--plant {plant}: the model {args.model} has {network.state_dim}-D "
                         f"states, the {plant} {dim}-D")
    result = evaluate_network(network, plant, n_heldout=args.heldout)
    report = result.to_json()
    curves = None
    if not args.no_curves:
        sample_counts, node_counts, n_nodes, n_samples = _curve_plan(network, args.quick)
        curves = learning_curves(
            plant, sample_counts=sample_counts, node_counts=node_counts, n_nodes=n_nodes,
            n_samples=n_samples, seed=int(state.get("seed", 0)),
            n_heldout=min(args.heldout, 1000), batch_size=int(state.get("batch_size", 5000)),
            network_params={k: v for k, v in network.get_params().items()
                            if k not in ("n_nodes", "random_state")})
        report["learning_curves"] = curves
    if args.out:
        from pda_net._plotting_pda import plot_A_hat_vs_true, plot_learning_curves

        os.makedirs(args.out, exist_ok=True)
        figures = [plot_A_hat_vs_true(result, os.path.join(args.out, f"{plant}_A_hat.png"),
                                      title=f"{plant}: {result.nodes} nodes")]
        figures.append(_plot_network(network, plant, args.out))
        if curves is not None:
            figures.append(plot_learning_curves(
                curves, os.path.join(args.out, f"{plant}_learning_curves.png"),
                title=f"{plant}: learned Φ̂ vs analytic Φ on held-out data"))
        report["figures"] = figures
    text = json.dumps(report, indent=2)
    if args.json == "-":
        print(text)
    else:
        with open(args.json, "w", encoding="utf-8") as handle:
            handle.write(text + "\n")
        summary = {k: report[k] for k in ("nodes", "edges", "phi_relative_error_median",
                                          "phi_relative_error_p90", "sign_proper_fraction")}
        print(json.dumps(summary), file=sys.stdout)
    return 0
