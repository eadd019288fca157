"""The ``pda-net`` command line.

Each subcommand lives in its own module with two functions, ``add_arguments(parser)`` and
``run(args) -> int``; :data:`SUBCOMMANDS` maps names to those modules, which are imported
only when their subcommand runs (so ``pda-net plan`` never imports the simulator).
"""

import argparse
import importlib
import importlib.util
import sys

SUBCOMMANDS = {
    "reproduce": ("pda_net.cli._reproduce", "reproduce the experiments of Section 3"),
    "simulate": ("pda_net.cli._simulate", "run one closed loop and save the trajectory"),
    "plan": ("pda_net.cli._plan", "plan a path by activity spreading on a map"),
    "train": ("pda_net.cli._train", "train the PDA network on a plant"),
    "evaluate": ("pda_net.cli._evaluate", "evaluate a trained PDA network"),
}


def _available():
    found = {}
    for name, (module, help_text) in SUBCOMMANDS.items():
        if importlib.util.find_spec(module) is not None:
            found[name] = (module, help_text)
    return found


def build_parser():
    parser = argparse.ArgumentParser(
        prog="pda-net",
        description="Self-organising path planning and SDS robust control "
                    "(Szepesvári & Lőrincz): reproduce, simulate, plan, train, evaluate.",
        epilog="Outputs are checked before any work starts: the folder of an output file "
               "must exist; a figure folder (reproduce/evaluate --out) is created if its "
               "parent exists. See pda-net COMMAND --help.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (module, help_text) in _available().items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).add_arguments(sub_parser)
        sub_parser.set_defaults(_module=module)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    # every subcommand allocates large arrays: no synchronous compaction stalls for NumPy's
    # huge-page advice (planners._memory; NUMPY_MADVISE_HUGEPAGE overrides)
    from planners import avoid_hugepage_stalls

    avoid_hugepage_stalls()
    try:
        return importlib.import_module(args._module).run(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, TypeError, FileNotFoundError, MemoryError) as error:
        print(f"pda-net {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
