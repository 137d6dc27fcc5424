"""The ``warp-sro`` command line: one subcommand per job.

Each job lives in its stage module, which provides ``add_arguments(parser)`` and ``run(args)``;
modules are imported only when their subcommand runs (torch and mujoco load only for ``fetch``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand -> (module, help)
COMMANDS = {
    "subgoals": ("warp_sro.pipeline", "learn the SR, find sub-goals by k-means++ and learn their options"),
    "evaluate": ("warp_sro.evaluate", "SMDP Q-learning evaluation of the six methods (Figure 4c)"),
    "reproduce": ("warp_sro.reproduce", "the whole Figure 4: four grids, six methods, a report page"),
    "incremental": ("warp_sro.incremental", "Incremental Successor Options (Algorithm 1, Figures 5 and 6)"),
    "fetch": ("warp_sro.fetch.cli", "Deep Successor Options on batched Fetch-Reach (Figure 7)"),
}


def add_common(parser: argparse.ArgumentParser, out_default: str):
    """Options every job has: device, seed, output folder, overwrite, recording, progress."""
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    parser.add_argument("--out", default=out_default, help=f"output folder (default: {out_default})")
    parser.add_argument("--force", action="store_true", help="overwrite a run folder that already holds results")
    parser.add_argument("--no-rrd", dest="rrd", action="store_false", help="do not write the rerun recording run.rrd")
    parser.add_argument("--quiet", action="store_true", help="no progress bars on stderr")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="warp-sro",
        description="Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) on batched Warp kernels.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        # Arguments are added lazily below, only for the subcommand given (keeps --help fast).
        p.set_defaults(_name=name)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            parser.error(f"unknown command {argv[0]!r}; choose one of: {', '.join(COMMANDS)}")
        parser.print_help()
        return 0 if argv else 2
    name = argv[0]
    module = importlib.import_module(COMMANDS[name][0])
    sub = argparse.ArgumentParser(prog=f"warp-sro {name}", description=COMMANDS[name][1],
                                  formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    module.add_arguments(sub)
    args = sub.parse_args(argv[1:])
    try:
        module.run(args)
    except KeyboardInterrupt:
        print("\ninterrupted: finished work is saved in the run folder", file=sys.stderr)
        return 130
    except (ValueError, FileExistsError, FileNotFoundError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
