"""``pda-net train``: explore a plant and train the PDA network, with checkpoints.

The model file doubles as the checkpoint: it carries the training bookkeeping (plant, seed,
batch size, samples done, the exploration generator's state). ``--resume`` reads it and
continues; an interrupted run (Ctrl-C) first saves the last consistent state (the one before
the batch it was interrupted in), so resuming loses nothing and gives the same network as an
uninterrupted run with the same seed.

On ``--resume`` the settings the checkpoint holds (``--plant``, ``--nodes``, ``--seed``,
``--batch-size``, ``--geometry-samples``, ``--samples``) default to the stored values, so
``pda-net train --out model.npz --resume`` is enough; a value that contradicts the checkpoint
is an error naming the option. ``--samples`` may differ: it is the total to train to, so a
larger value trains a finished model further (the continuation equals a single longer run
when the samples done so far are a whole number of batches).
"""

from __future__ import annotations

import sys

# Defaults of a fresh run. The parser's defaults are None so that ``run`` can tell an option
# the user gave from one left out (which, on --resume, means "as in the checkpoint").
_FRESH_DEFAULTS = {"nodes": 100, "samples": 40000, "seed": 0, "batch_size": 1000,
                   "geometry_samples": None}


def add_arguments(parser):
    from pda_net.cli._paths import FILE_RULE

    on_resume = "; on --resume: the checkpoint's"
    parser.add_argument("--plant", choices=("bioreactor", "arm"), default=None,
                        help="plant to explore (required unless --resume)")
    parser.add_argument("--nodes", type=int, default=None,
                        help=f"geometry-layer neurons (default 100{on_resume})")
    parser.add_argument("--samples", type=int, default=None,
                        help="total exploration samples, development phase included (default "
                             f"40000{on_resume}; on --resume a larger value trains further)")
    parser.add_argument("--seed", type=int, default=None,
                        help=f"seed of exploration and network (default 0{on_resume})")
    parser.add_argument("--out", required=True,
                        help=f"model file (.npz); also the checkpoint ({FILE_RULE})")
    parser.add_argument("--batch-size", type=int, default=None,
                        help=f"samples per batch (default 1000{on_resume}; fixed for a run)")
    parser.add_argument("--checkpoint-every", type=int, default=10000,
                        help="save a checkpoint every this many samples (0: never)")
    parser.add_argument("--geometry-samples", type=int, default=None,
                        help=f"length of the development phase (default 60 x nodes{on_resume})")
    parser.add_argument("--resume", action="store_true",
                        help="continue the training stored in --out (other options default "
                             "to the stored settings)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _positive(value, name, minimum=1):
    if value is None or value < minimum:
        raise ValueError(f"--{name} must be >= {minimum}, got {value}")


def _from_checkpoint(args, network, state):
    """Fill the options left out with the checkpoint's settings; reject contradicting ones.

    Returns the resolved settings as a new namespace (``args`` is not modified).
    """
    import argparse

    stored = {
        "plant": state["plant"],
        "nodes": int(network.n_nodes),
        "seed": int(state["seed"]),
        "batch_size": int(state["batch_size"]),
        # The effective length (None in the file means the default 60 x nodes).
        "geometry_samples": int(network.geometry_samples_),
    }
    resolved = argparse.Namespace(**vars(args))
    for key, value in stored.items():
        given = getattr(args, key)
        if given is None:
            setattr(resolved, key, value)
        elif given != value:
            option = "--" + key.replace("_", "-")
            raise ValueError(f"--resume: {option} {given} conflicts with the checkpoint "
                             f"{args.out}, which was trained with {option} {value} (leave "
                             f"{option} out to use the stored value)")
    if args.samples is None:
        resolved.samples = int(state["n_samples"])
    if network.random_state != resolved.seed:
        raise ValueError(f"--resume: {args.out} holds a network seeded with "
                         f"{network.random_state}, but its training state says --seed "
                         f"{resolved.seed}")
    return resolved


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
    import argparse
    import copy
    import os

    from tqdm import tqdm

    from pda_net._exploration import Exploration
    from pda_net._io import load_network, save_network
    from pda_net._network import PDANetwork
    from pda_net.cli._paths import check_output_file

    check_output_file(args.out, "--out")
    for key, minimum in (("nodes", 3), ("samples", 1), ("batch_size", 1),
                         ("geometry_samples", 1)):
        if getattr(args, key) is not None:
            _positive(getattr(args, key), key.replace("_", "-"), minimum)
    if args.checkpoint_every < 0:
        raise ValueError(f"--checkpoint-every must be >= 0, got {args.checkpoint_every}")

    if args.resume:
        if not os.path.exists(args.out):
            raise FileNotFoundError(f"--resume: no checkpoint at {args.out}")
        network = load_network(args.out)
        state = network.training_state_
        required = ("plant", "seed", "n_samples", "batch_size", "samples_done",
                    "exploration")
        if not isinstance(state, dict) or any(key not in state for key in required):
            raise ValueError(f"--resume: {args.out} holds no training state")
        args = _from_checkpoint(args, network, state)
        exploration = Exploration(args.plant, random_state=args.seed)
        exploration.set_state(state["exploration"])
        done = int(state["samples_done"])
        if done > args.samples:
            raise ValueError(f"--resume: the checkpoint has already seen {done} samples, "
                             f"more than --samples {args.samples}")
    else:
        if args.plant is None:
            raise ValueError("--plant is required (unless --resume continues a checkpoint)")
        args = argparse.Namespace(**{**vars(args), **{
            key: value if getattr(args, key) is None else getattr(args, key)
            for key, value in _FRESH_DEFAULTS.items()}})
        exploration = Exploration(args.plant, random_state=args.seed)
        network = PDANetwork(args.nodes, geometry_samples=args.geometry_samples,
                             random_state=args.seed)
        done = 0
    batch_size = args.batch_size
    if network.geometry_samples_ >= args.samples:
        raise ValueError(f"--samples {args.samples} leaves nothing for the PDA map after "
                         f"the development phase of {network.geometry_samples_} samples")

    def save(net, n_done, explorer, complete):
        save_network(net, args.out,
                     training=_training_state(args, batch_size, n_done, explorer, complete))

    if args.resume and done == args.samples:
        if not state.get("complete"):  # a checkpoint written just as the last batch ended
            save(network, done, exploration, True)
        print(f"nothing left to train: {args.out} has seen all --samples {args.samples} "
              f"({network.nodes_.shape[0]} nodes, {network.edges_.shape[0]} lateral "
              "connections); give a larger --samples to train further")
        return 0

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

