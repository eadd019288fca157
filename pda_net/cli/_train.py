"""``pda-net train``: explore a plant and train the PDA network, with checkpoints.

The model file doubles as the checkpoint: it carries the training bookkeeping (plant, seed,
batch size, samples done, the exploration generator's state). ``--resume`` reads it and
continues; an interrupted run (Ctrl-C) first saves the last consistent state (the one before
the batch it was interrupted in), so resuming loses nothing and gives the same network as an
uninterrupted run with the same seed.
"""

from __future__ import annotations

import sys


def add_arguments(parser):
    parser.add_argument("--plant", choices=("bioreactor", "arm"), required=True,
                        help="plant to explore")
    parser.add_argument("--nodes", type=int, default=100, help="geometry-layer neurons")
    parser.add_argument("--samples", type=int, default=40000,
                        help="total exploration samples (development phase included)")
    parser.add_argument("--seed", type=int, default=0, help="seed of exploration and network")
    parser.add_argument("--out", required=True, help="model file (.npz); also the checkpoint")
    parser.add_argument("--batch-size", type=int, default=None,
                        help="samples per batch (default 1000; fixed for a run)")
    parser.add_argument("--checkpoint-every", type=int, default=10000,
                        help="save a checkpoint every this many samples (0: never)")
    parser.add_argument("--geometry-samples", type=int, default=None,
                        help="length of the development phase (default 60 x nodes)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the training stored in --out")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _positive(value, name, minimum=1):
    if value is None or value < minimum:
        raise ValueError(f"--{name} must be >= {minimum}, got {value}")


def _train_batch(network, exploration, n):
    """One batch: explore ``n`` triples and learn from them (a seam for the tests)."""
    network.partial_fit(*exploration.sample(n))


def _training_state(args, batch_size, done, exploration, complete):
    return {
        "plant": args.plant,
        "seed": int(args.seed),
        "n_samples": int(args.samples),
        "batch_size": int(batch_size),
        "samples_done": int(done),
        "exploration": exploration.get_state(),
        "complete": bool(complete),
    }


def run(args) -> int:
    import copy
    import os

    from tqdm import tqdm

    from pda_net._exploration import Exploration
    from pda_net._io import load_network, save_network
    from pda_net._network import PDANetwork

    _positive(args.nodes, "nodes", 3)
    _positive(args.samples, "samples")
    if args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")
    if args.batch_size is not None:
        _positive(args.batch_size, "batch-size")

    if args.resume:
        if not os.path.exists(args.out):
            raise FileNotFoundError(f"--resume: no checkpoint at {args.out}")
        network = load_network(args.out)
        state = network.training_state_
        if not state:
            raise ValueError(f"--resume: {args.out} holds no training state")
        for key, given in (("plant", args.plant), ("seed", args.seed)):
            if state[key] != given:
                raise ValueError(f"--resume: the checkpoint was trained with --{key} "
                                 f"{state[key]}, not {given}")
        if network.n_nodes != args.nodes:
            raise ValueError(f"--resume: the checkpoint has {network.n_nodes} nodes, not "
                             f"{args.nodes}")
        batch_size = int(state["batch_size"])
        if args.batch_size is not None and args.batch_size != batch_size:
            raise ValueError(f"--resume: the checkpoint uses --batch-size {batch_size}; a "
                             f"different batch size would change the result")
        exploration = Exploration(args.plant, random_state=args.seed)
        exploration.set_state(state["exploration"])
        done = int(state["samples_done"])
        if done > args.samples:
            raise ValueError(f"--resume: the checkpoint has already seen {done} samples, "
                             f"more than --samples {args.samples}")
    else:
        batch_size = 1000 if args.batch_size is None else args.batch_size
        exploration = Exploration(args.plant, random_state=args.seed)
        network = PDANetwork(args.nodes, geometry_samples=args.geometry_samples,
                             random_state=args.seed)
        done = 0
    if network.geometry_samples_ >= args.samples:
        raise ValueError(f"--samples {args.samples} leaves nothing for the PDA map after "
                         f"the development phase of {network.geometry_samples_} samples")

    def save(net, n_done, explorer, complete):
        save_network(net, args.out,
                     training=_training_state(args, batch_size, n_done, explorer, complete))

    bar = tqdm(total=args.samples, initial=done, unit="sample", desc=f"train {args.plant}",
               disable=args.no_progress or not sys.stderr.isatty())
    last_checkpoint = done
    snapshot = None
    try:
        while done < args.samples:
            # The last consistent state, saved if this batch is interrupted.
            snapshot = (copy.deepcopy(network), copy.deepcopy(exploration), done)
            n = min(batch_size, args.samples - done)
            _train_batch(network, exploration, n)
            done += n
            bar.update(n)
            if args.checkpoint_every and done - last_checkpoint >= args.checkpoint_every:
                save(network, done, exploration, False)
                last_checkpoint = done
    except KeyboardInterrupt:
        bar.close()
        net, explorer, n_done = snapshot if snapshot is not None else (network, exploration,
                                                                         done)
        if hasattr(net, "geometry_"):
            save(net, n_done, explorer, False)
            print(f"interrupted: checkpoint of {n_done} samples saved to {args.out}; "
                  f"continue with --resume", file=sys.stderr)
        else:
            print("interrupted before the first batch: nothing saved", file=sys.stderr)
        return 130
    bar.close()
    save(network, done, exploration, True)
    print(f"trained {args.plant}: {network.nodes_.shape[0]} nodes, "
          f"{network.edges_.shape[0]} lateral connections, {done} samples -> {args.out}")
    return 0

