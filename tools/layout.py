"""The code layout, from the tree: the README's "Code layout" section (a line per layer) and the
module list of docs/architecture.md (a row per module, its docstring's first sentence), written
between their markers, so that neither can drift from the folders. ``--check`` writes nothing and
exits 1 (naming the file) when either differs from what the tree gives.

    python tools/layout.py [--check]

The layers are ``warp_sro.LAYERS`` (the folders of warp_sro/, lowest first; tests/test_layers.py
checks the imports against the same order).
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from warp_sro import LAYERS  # noqa: E402

MARK = "<!-- layout: {} (tools/layout.py writes this part) -->"


def first_sentence(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    para = " ".join(doc.split("\n\n")[0].split())
    m = re.search(r"(?<![.:][a-z])(?<!\.)\.(?!\.)(\s|$)", para)  # not e.g., not ...
    text = para[: m.start() + 1] if m else para
    return text.replace("``", "`").replace("|", "\\|")  # reST's literals as Markdown's


def headline(text: str, most: int = 100) -> str:
    """A sentence for one line: up to its first "; ", and up to its first ": " when still long."""
    text = text.split("; ")[0]
    return text.split(": ")[0] if len(text) > most else text


def folder(layer: str) -> Path:
    return ROOT / "kernels" if layer == "kernels" else ROOT / "warp_sro" / layer


def modules(layer: str) -> list[Path]:
    if layer == "cli":
        return [ROOT / "warp_sro" / "cli.py", ROOT / "warp_sro" / "__main__.py"]
    return sorted(p for p in folder(layer).rglob("*.py") if p.name != "__init__.py")


def shown(path: Path) -> str:
    return str(path.relative_to(ROOT))


def readme_part() -> str:
    lines = ["```"]
    for layer in reversed(LAYERS):
        where = "warp_sro/cli.py" if layer == "cli" else shown(folder(layer)) + "/"
        about = first_sentence(ROOT / "warp_sro" / "cli.py" if layer == "cli" else folder(layer) / "__init__.py")
        lines.append(f"{where:<20} {headline(about).replace('`', '')}")
    return "\n".join(lines + ["```"])


def architecture_part() -> str:
    out = []
    for layer in reversed(LAYERS):
        about = "" if layer == "cli" else " " + first_sentence(folder(layer) / "__init__.py")
        out += [f"### {layer}", "", about.strip(), "", "| module | what it is |", "|---|---|"]
        out += [f"| `{shown(p)}` | {first_sentence(p)} |" for p in modules(layer)]
        out.append("")
    return "\n".join(out).rstrip()


def replace(text: str, name: str, body: str, path: Path) -> str:
    start, end = MARK.format(name + " start"), MARK.format(name + " end")
    if start not in text or end not in text:
        raise SystemExit(f"{path}: no {start} ... {end} markers; add them where the {name} goes")
    head, rest = text.split(start, 1)
    return f"{head}{start}\n{body}\n{end}{rest.split(end, 1)[1]}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--check", action="store_true", help="write nothing; exit 1 if a file differs from the tree")
    a = p.parse_args(argv)
    stale = []
    for path, name, body in ((ROOT / "README.md", "layers", readme_part()),
                             (ROOT / "docs" / "architecture.md", "modules", architecture_part())):
        text = path.read_text()
        new = replace(text, name, body, path)
        if new != text:
            stale.append(path)
            if not a.check:
                path.write_text(new)
    if a.check and stale:
        print(f"out of date with the tree: {', '.join(map(str, stale))}; run python tools/layout.py")
        return 1
    print(("checked: " if a.check else "wrote: ") + "README.md, docs/architecture.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
