"""Same results: small evaluate, reproduce, incremental and subgoals runs on the CPU give the bytes of
curves.csv and of the results in summary.json (less the wall times) that the fixture holds.

The fixture (tests/fixtures/outputs.json) holds the results of the current defaults; a change that
means to change results rebuilds it (``python tests/jobs/test_outputs.py``) and says why in its commit
message."""

import hashlib
import json
import sys
from pathlib import Path

import pytest

from warp_sro import cli

FIXTURE = Path(__file__).parents[1] / "fixtures" / "outputs.json"
# Numbers that depend on the machine, not on the results.
TIMING = ("seconds", "learner_steps_per_s")

RUNS = {
    "evaluate": ["evaluate", "--env", "grid-1", "--pairs", "20", "--seeds", "2", "--steps", "4000", "--evals", "8",
                 "--checkpoint-every", "2", "--sr.updates", "200000", "--options.steps", "100000"],
    "reproduce": ["reproduce", "--grids", "grid-1,grid-2", "--steps-scale", "0.08", "--pairs", "10", "--seeds", "2",
                  "--evals", "4", "--checkpoint-every", "1", "--methods", "q,sr,sr-ae", "--sr.updates", "100000",
                  "--options.steps", "50000"],
    "incremental": ["incremental", "--env", "grid-1", "--incremental.horizon", "30", "--incremental.iterations", "4",
                    "--incremental.episodes", "3", "--incremental.k", "2", "--options.steps", "1000", "--seeds", "2"],
    "subgoals": ["subgoals", "--env", "grid-1", "--k", "2", "--sr.updates", "200000", "--options.steps", "100000"],
}
# The files of each run whose bytes are compared (JSON files less their timings).
FILES = {
    "evaluate": ["curves.csv", "summary.json", "returns.npz"],
    "reproduce": ["grid-1/curves.csv", "grid-1/summary.json", "grid-2/curves.csv", "grid-2/summary.json",
                  "verdicts.json", "grid-1/returns.npz", "grid-2/returns.npz"],
    "incremental": ["summary.json"],
    "subgoals": ["subgoals.json"],
}


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMING}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def digest(path: Path) -> str:
    data = path.read_bytes()
    if path.suffix == ".json":
        data = json.dumps(_strip(json.loads(data)), indent=2, sort_keys=False).encode()
    return hashlib.sha256(data).hexdigest()


def run(job: str, out: Path) -> dict:
    assert cli.main([*RUNS[job], "--quiet", "--no-rrd", "--out", str(out)]) == 0
    return {f: digest(out / f) for f in FILES[job]}


@pytest.mark.slow
@pytest.mark.parametrize("job", list(RUNS))
def test_outputs_are_the_fixtures_bytes(job, tmp_path):
    expected = json.loads(FIXTURE.read_text())[job]
    assert run(job, tmp_path / job) == expected


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        table = {job: run(job, Path(tmp) / job) for job in RUNS}
    FIXTURE.parent.mkdir(exist_ok=True)
    FIXTURE.write_text(json.dumps(table, indent=2) + "\n")
    print(json.dumps(table, indent=2), file=sys.stderr)
