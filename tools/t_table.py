"""Writes warp_sro/analysis/t_table.py: the two-sided 95 % Student-t quantiles t_{0.975, df} for df = 1..1000,
from ``scipy.stats.t.ppf``, so that a run's intervals need no import of ``scipy.stats`` (about
1.3 s of every process) and keep the bits SciPy gives. tests/analysis/test_stats.py checks every entry
against SciPy.

    python tools/t_table.py            # write it
    python tools/t_table.py --check    # exit 1 if the committed table is not what this writes
"""

from __future__ import annotations

from pathlib import Path

MAX_DF = 1000
LEVEL = 0.95


def table() -> list[float]:
    from scipy import stats

    return [float(stats.t.ppf(0.5 + LEVEL / 2, df)) for df in range(1, MAX_DF + 1)]


def main():
    import sys

    values = table()
    rows = "\n".join("    " + " ".join(f"{v!r}," for v in values[i:i + 4]) for i in range(0, len(values), 4))
    text = (f'"""Student-t quantiles t_(0.975, df) for df = 1..{MAX_DF} (two-sided 95 %), as ``scipy.stats.t.ppf``\n'
            'gives them (written by tools/t_table.py; tests/analysis/test_stats.py checks them against SciPy)."""\n\n'
            f"LEVEL = {LEVEL}\n"
            f"T975 = (\n{rows}\n)\n")
    path = Path(__file__).resolve().parents[1] / "warp_sro" / "analysis" / "t_table.py"
    if "--check" in sys.argv[1:]:
        same = path.read_text() == text
        print(f"{path}: {'as this tool writes it' if same else 'differs from what this tool writes'}")
        sys.exit(0 if same else 1)
    path.write_text(text)
    print(f"wrote {path} ({MAX_DF} quantiles)")


if __name__ == "__main__":
    main()
