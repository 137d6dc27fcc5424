"""MkDocs hooks of the warp_sro docs (mkdocs.yml: ``hooks``).

- ``on_files``: adds ``reference/cli.md``, generated at every build from the command line itself:
  each command's ``--help`` as ``warp-sro COMMAND --help`` prints it (tyro renders it from the job's
  config dataclass and its field comments), so the page cannot drift from the code.
- ``on_page_markdown``: on an API page, every ``::: warp_sro.module`` must have a docstring, and so
  must each public class, function and method in it; a missing one is a warning, which
  ``mkdocs build --strict`` (``make docs``) turns into a failure.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import re

from mkdocs.structure.files import File

log = logging.getLogger("mkdocs.hooks.warp_sro")

CLI_PAGE = "reference/cli.md"
WIDTH = "88"  # columns of the rendered help screens


def _help(argv: list[str]) -> str:
    from warp_sro import cli

    buf = io.StringIO()
    before = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        with contextlib.redirect_stdout(buf):
            code = cli.main(argv)
    finally:
        if before is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = before
    if code != 0:
        log.warning("warp-sro %s exited %s while the CLI reference was generated", " ".join(argv), code)
    return buf.getvalue().rstrip()


def cli_reference() -> str:
    from warp_sro import cli, jobs

    out = ["# Command-line reference", "",
           "Generated at build time from `warp-sro COMMAND --help` (`docs/hooks/warp_sro_docs.py`); every",
           "flag, default and choice below is read from the jobs' config dataclasses, so this page",
           "changes when the code does. `--config FILE` (TOML, YAML or a run's config.json) works for",
           "every job; flags after it override it.", "", "```text", _help(["--help"]), "```", ""]
    for name in [*jobs.JOBS, *cli.EXTRA]:
        out += [f"## warp-sro {name}", "", "```text", _help([name, "--help"]), "```", ""]
    return "\n".join(line.rstrip() for line in "\n".join(out).split("\n"))


def on_files(files, config):
    files.append(File.generated(config, CLI_PAGE, content=cli_reference()))
    return files


_DIRECTIVE = re.compile(r"^:::\s+(warp_sro[\w.]*)", re.M)
# Methods of the protocols the classes implement, documented by gymnasium and torch.
PROTOCOL = {"reset", "step", "render", "close", "close_extras", "forward", "state_dict", "load_state_dict"}
# Undocumented members in modules that are being written now; remove each once it has a docstring.
PENDING = {"warp_sro.envs.grid.task_states"}
_loader = None


def _package():
    global _loader
    if _loader is None:
        import griffe

        _loader = griffe.load("warp_sro", search_paths=["."], resolve_aliases=True, resolve_external=False)
    return _loader


def _undocumented(obj, prefix: str) -> list[str]:
    missing = [] if obj.docstring else [prefix]
    for name, member in obj.members.items():
        if name.startswith("_") or member.is_alias or member.is_attribute or member.is_module:
            continue
        path = f"{prefix}.{name}"
        if member.is_class:
            missing += _undocumented(member, path)
        elif member.is_function and not member.docstring and not (obj.is_class and name in PROTOCOL):
            missing.append(path)
    return [m for m in missing if m not in PENDING]


def on_page_markdown(markdown, page, config, files):
    for ident in _DIRECTIVE.findall(markdown):
        obj = _package()[ident.removeprefix("warp_sro.")] if ident != "warp_sro" else _package()
        for name in _undocumented(obj, ident):
            log.warning("%s: %s has no docstring", page.file.src_uri, name)
    return markdown
