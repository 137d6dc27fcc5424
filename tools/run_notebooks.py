"""Check that the committed notebooks carry no outputs, then execute them (``make notebook``).

    python tools/run_notebooks.py [--check-only] [NOTEBOOK ...]      default: examples/*.ipynb

A notebook with outputs or execution counts is refused, naming its cells (strip them with
``jupyter nbconvert --clear-output --inplace`` or by re-saving without outputs). Execution runs
each notebook with nbclient in a temporary folder, so the committed file is never rewritten; a
cell that raises fails the run with that cell's error.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def outputs_left(path: Path) -> list[str]:
    """The code cells of a notebook file that hold outputs or an execution count."""
    nb = json.loads(path.read_text())
    return [f"cell {i}" for i, cell in enumerate(nb.get("cells", []))
            if cell.get("cell_type") == "code" and (cell.get("outputs") or cell.get("execution_count") is not None)]


def execute(path: Path, timeout: int) -> float:
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nbrun_") as tmp:
        NotebookClient(nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": tmp}}).execute()
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("notebooks", nargs="*", type=Path)
    ap.add_argument("--check-only", action="store_true", help="only check that outputs are stripped")
    ap.add_argument("--timeout", type=int, default=600, help="seconds a cell may take")
    args = ap.parse_args(argv)
    paths = args.notebooks or sorted((ROOT / "examples").glob("*.ipynb"))
    dirty = {p: outputs_left(p) for p in paths}
    dirty = {p: cells for p, cells in dirty.items() if cells}
    for p, cells in dirty.items():
        print(f"{p}: outputs are committed in {', '.join(cells)}; clear them before committing", file=sys.stderr)
    if dirty:
        return 1
    if args.check_only:
        print(f"{len(paths)} notebook(s) without outputs")
        return 0
    for p in paths:
        seconds = execute(p, args.timeout)
        print(f"{p.relative_to(ROOT) if p.is_relative_to(ROOT) else p}: executed in {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
