"""rliable's own results on fixed scores, kept as tests/fixtures/rliable.json for tests/analysis/test_stats.py.

``warp_sro.analysis.bootstrap`` computes what rliable (Agarwal et al., NeurIPS 2021) computes: the IQM and
the mean with stratified bootstrap intervals, the probability of improvement and performance
profiles. rliable is not a dependency (its ``library`` module needs arch, which does not import
against pandas 3), so the suite compares against this file, made by rliable itself in an
environment where it imports:

    python3 -m venv /tmp/rl && /tmp/rl/bin/pip install "pandas<3" rliable
    /tmp/rl/bin/python tools/rliable_reference.py          # writes tests/fixtures/rliable.json

The scores are in the file; rliable's intervals use 50,000 replicates (20,000 for the profile), so
their Monte Carlo error is small beside that of warp_sro's 2,000.
"""

from __future__ import annotations

import importlib.metadata
import json
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "tests" / "fixtures" / "rliable.json"


def main() -> int:
    from rliable import library, metrics

    rng = np.random.default_rng(2021)
    task = np.array([0.0, 2.0, -1.5])  # tasks of different levels, so that resampling within a task matters
    x = rng.normal(1.0, 1.0, size=(10, 3)) + task  # (runs, tasks): rliable's layout
    y = rng.normal(0.4, 1.2, size=(10, 3)) + task
    taus = np.linspace(-2.0, 5.0, 15)
    state = np.random.RandomState(0)

    def interval(func, scores, reps=50_000):
        point, ci = library.get_interval_estimates({"s": scores}, func, reps=reps, random_state=state)
        return {"point": float(np.ravel(point["s"])[0]), "low": float(np.ravel(ci["s"])[0]),
                "high": float(np.ravel(ci["s"])[1])}

    iqm = interval(lambda s: np.array([metrics.aggregate_iqm(s)]), x)
    mean = interval(lambda s: np.array([metrics.aggregate_mean(s)]), x)
    pairs = {"x,y": [x, y]}
    p_point, p_ci = library.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=50_000,
                                                   random_state=state)
    np.random.seed(0)  # create_performance_profile draws from NumPy's global state
    profiles, profile_cis = library.create_performance_profile({"x": x}, taus, reps=20_000)
    out = {
        "made_by": f"rliable {importlib.metadata.version('rliable')}, numpy {np.__version__}; "
                   "tools/rliable_reference.py",
        "x": x.tolist(), "y": y.tolist(), "taus": taus.tolist(),
        "iqm": iqm, "mean": mean,
        "improvement": {"point": float(np.ravel(p_point["x,y"])[0]), "low": float(np.ravel(p_ci["x,y"])[0]),
                        "high": float(np.ravel(p_ci["x,y"])[1])},
        "profile": {"fraction": np.ravel(profiles["x"]).tolist(), "low": np.ravel(profile_cis["x"][0]).tolist(),
                    "high": np.ravel(profile_cis["x"][1]).tolist()},
    }
    OUT.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {OUT}: IQM {iqm}, P(X > Y) {out['improvement']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
