"""The ``warp-sro`` command line: one subcommand per job, generated from the job's config
dataclass by tyro (the single source of every setting and its default).

    warp-sro JOB [--config FILE] [flags]      FILE: TOML, YAML, or a run's own config.json;
                                              flags override it
    warp-sro JOB --config runs/x/config.json --out runs/y      reruns run x exactly
    warp-sro sweep SPEC | compare RUN ... | plot RUN

Nested settings are ``--sr.gamma``, ``--options.lr``, ``--smdp.eps-end``, ...; earlier flag names
(``--sr-gamma``, ``--option-lr``, ``--eps-end``, ...) are aliases listed in each job's ``Job.aliases``.
Job modules load only when their subcommand runs.
"""

from __future__ import annotations

import dataclasses
import importlib
import sys
import warnings
from pathlib import Path
from typing import Annotated

import tyro

from warp_sro import __version__, jobs
from warp_sro.base import device as _device
from warp_sro.base.config import from_dict, load_file
from warp_sro.base.stop import Interrupted

EXTRA = {
    "sweep": ("warp_sro.jobs.sweep", "many runs of one job over axes of its config, on Ray"),
    "compare": ("warp_sro.jobs.compare", "a table and a figure comparing runs or sweeps"),
    "plot": ("warp_sro.jobs.plot", "redraw a run's figures from its files"),
    "study": ("warp_sro.jobs.study", "verdicts on the paper's claims over the variants of a study's sweeps"),
}


def _usage() -> str:
    rows = [f"  {name:<12} {help_text}" for name, (_, help_text) in {**jobs.JOBS, **EXTRA}.items()]
    return ("usage: warp-sro [--version] COMMAND [--config FILE] [flags]\n\n"
            "Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) on batched Warp kernels.\n\n"
            "commands:\n" + "\n".join(rows) + "\n\n`warp-sro COMMAND --help` lists its flags and defaults.")


def rewrite_aliases(argv: list[str], aliases: dict[str, str]) -> list[str]:
    """Earlier flag names -> today's (``--sr-gamma 0.9`` -> ``--sr.gamma 0.9``; also ``--x=v``)."""
    out = []
    for a in argv:
        name, eq, value = a.partition("=")
        if name in aliases:
            new = aliases[name]
            out.extend(new if isinstance(new, list) else [new + (eq + value if eq else "")])
        else:
            out.append(a)
    return out


def _take_option(argv: list[str], flag: str) -> tuple[str | None, list[str]]:
    """Remove ``flag VALUE`` (or ``flag=VALUE``) from argv; return the value."""
    rest, value, i = [], None, 0
    while i < len(argv):
        a = argv[i]
        if a == flag:
            if i + 1 >= len(argv):
                raise ValueError(f"{flag} needs a value")
            value = argv[i + 1]
            i += 2
            continue
        if a.startswith(flag + "="):
            value = a.split("=", 1)[1]
        else:
            rest.append(a)
        i += 1
    return value, rest


def parse(job: str, argv: list[str]):
    """(config, RunOptions) of ``warp-sro JOB argv``; raises SystemExit on --help or a bad flag."""
    spec = jobs.get(job)
    argv = rewrite_aliases(argv, spec.aliases)
    # `--resume DIR` (the earlier form) means `--resume --out DIR`.
    for i, a in enumerate(argv[:-1]):
        if a == "--resume" and not argv[i + 1].startswith("-"):
            argv = argv[:i] + ["--resume", "--out", argv[i + 1]] + argv[i + 2:]
            break
    config_file, argv = _take_option(argv, "--config")
    base = from_dict(spec.config, load_file(config_file)) if config_file else spec.config()
    if "--resume" in argv and not config_file:
        out, _ = _take_option(list(argv), "--out")
        out = out or spec.out
        if (Path(out) / "config.json").exists():
            base, _ = jobs.load_saved(job, Path(out))

    Args, Run = args_class(job, with_run=True)
    args = jobs.parse_args(Args, argv, default=Args(base, Run()), prog=f"warp-sro {job}")
    return args.cfg, jobs.RunOptions(**dataclasses.asdict(args.run))


def args_class(job: str, with_run: bool = False):
    """The dataclass tyro parses: the job's settings and the run options it takes
    (``jobs.run_options_class``), both without a flag prefix (--pairs, --out; nested settings keep
    theirs: --sr.gamma). With ``with_run``: (that class, its run-options class)."""
    spec = jobs.get(job)
    Run = jobs.run_options_class(spec)
    Args = dataclasses.make_dataclass("Args", [("cfg", Annotated[spec.config, tyro.conf.arg(name="")]),
                                               ("run", Annotated[Run, tyro.conf.arg(name="")])])
    Args.__doc__ = description(job)
    return (Args, Run) if with_run else Args


def description(job: str) -> str:
    """The paragraph above a job's flags in ``--help``."""
    spec = jobs.get(job)
    text = jobs.JOBS[job][1][0].upper() + jobs.JOBS[job][1][1:] + "."
    text += "\n\nWith --config FILE the settings come from TOML, YAML or a run's config.json; flags after it override them."
    if spec.aliases:
        text += f"\n\nOlder flag names that also work: {', '.join(spec.aliases)}."
    return text


def flags(job: str) -> set[str]:
    """Every flag of a job's command line (for the test that flags and fields match)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        parser = tyro.extras.get_parser(args_class(job))
    out = set()

    def walk(p):
        for action in p._actions:
            out.update(o for o in action.option_strings if o.startswith("--"))
            choices = getattr(action, "choices", None)
            if isinstance(choices, dict):  # subparsers (a Literal's choices are a list of values)
                for sub in choices.values():
                    if hasattr(sub, "_actions"):
                        walk(sub)

    walk(parser)
    return out - {"--help"}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)

    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"warp-sro {__version__}")
        return 0
    name = argv[0]
    _device.init()  # before anything touches Warp: no CUDA-driver line on a machine without one
    if name in EXTRA:
        return importlib.import_module(EXTRA[name][0]).main(name, argv[1:])
    if name not in jobs.JOBS:
        print(f"warp-sro: unknown command {name!r}; choose one of: {', '.join([*jobs.JOBS, *EXTRA])}", file=sys.stderr)
        return 2
    try:
        cfg, opts = parse(name, argv[1:])
        jobs.launch(name, cfg, opts)
    except SystemExit as err:  # tyro: --help (0) or a bad flag (2)
        return int(err.code or 0)
    except Interrupted as err:
        print(f"\nwarp-sro {name}: {err.message}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"\nwarp-sro {name}: stopped at once (second Ctrl-C); the last checkpoint is kept", file=sys.stderr)
        return 130
    except (ValueError, FileExistsError, FileNotFoundError, OSError) as err:
        print(f"warp-sro {name}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
