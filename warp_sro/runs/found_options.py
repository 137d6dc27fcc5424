"""The hand-off from option discovery to the evaluation: ``FoundOptions``, one value that goes from
``discovery.discover`` to the evaluators, through a Ray task's return and a run folder's
``discovery.npz``, and is drawn from in memory.

A saved ``FoundOptions`` carries the settings that made it (a fingerprint: the map's content and
every setting discovery depends on); loading it under other settings is refused, so a resumed run
never evaluates options found for another k, map or seed."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from warp_sro.base.config import to_jsonable
from warp_sro.runs import files
from warp_sro.tabular.discovery import Discovery, discover, eigen_subgoals
from warp_sro.tabular.evaluate import EvaluateConfig, OptionSet

STAGES = ("sr", "kmeans", "options", "option_quality")  # the timed stages of discovery, in seconds


class StaleDiscovery(files.DamagedFile):
    """A saved discovery made with other settings than the run's."""


@dataclasses.dataclass
class FoundOptions:
    """Per seed: the SR-options and Eigen-options as OptionSets (policy, beta (seeds, k, nstate);
    the SR-options' size_ratio is cluster size / mean size, AE's ratio), the sub-goal states each
    heads for (seeds, k), the cluster sizes (seeds, k), the SR's relative error to the exact SR
    (seeds,), and the wall time of each stage."""

    sr: OptionSet
    eigen: OptionSet
    subgoals: np.ndarray
    eigen_subgoals: np.ndarray
    sizes: np.ndarray
    sr_error: np.ndarray
    seconds: dict
    quality: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def from_discovery(cls, found: Discovery) -> "FoundOptions":
        return cls(OptionSet.from_options(found.options, found.subgoals.sizes),
                   OptionSet.from_options(found.eigen_options), found.subgoals.states,
                   eigen_subgoals(found.eigen_options), found.subgoals.sizes, np.asarray(found.sr_error),
                   {k: float(found.seconds.get(k, 0.0)) for k in STAGES}, found.quality)

    def sets(self) -> dict[str, OptionSet]:
        """The option sets by the names the methods use (``METHODS[m].option_set``)."""
        return {"sr": self.sr, "eigen": self.eigen}

    # -- the file
    def arrays(self) -> dict:
        return {"sr_policy": self.sr.policy, "sr_beta": self.sr.beta, "sizes": self.sizes, "subgoals": self.subgoals,
                "eigen_policy": self.eigen.policy, "eigen_beta": self.eigen.beta,
                "eigen_subgoals": self.eigen_subgoals, "sr_error": self.sr_error,
                "seconds": np.array([self.seconds.get(k, 0.0) for k in STAGES]),
                "quality": np.array(json.dumps(self.quality))}

    @classmethod
    def from_arrays(cls, d: dict) -> "FoundOptions":
        sizes = d["sizes"]
        ratio = (sizes.astype(np.float64) / sizes.astype(np.float64).mean(axis=1, keepdims=True)).astype(np.float32)
        return cls(OptionSet(d["sr_policy"], d["sr_beta"], ratio),
                   OptionSet(d["eigen_policy"], d["eigen_beta"], np.ones(d["eigen_policy"].shape[:2], np.float32)),
                   d["subgoals"], d["eigen_subgoals"], sizes, d["sr_error"],
                   dict(zip(STAGES, (float(x) for x in d["seconds"]))), json.loads(str(d["quality"])))

    def save(self, path: str | Path, fingerprint: str) -> Path:
        return files.save_npz(path, **self.arrays(), settings=np.array(fingerprint))

    @classmethod
    def load(cls, path: str | Path, fingerprint: str) -> "FoundOptions":
        """The discovery saved in ``path``; refused (``StaleDiscovery``) when it was made with other
        settings than ``fingerprint``, or damaged (``files.DamagedFile``)."""
        fix = f"delete {path} and resume to rediscover the options"
        d = files.load_npz(path, "the option discovery", fix)
        saved = str(d.pop("settings", ""))
        if saved != fingerprint:
            try:
                then, now = json.loads(saved), json.loads(fingerprint)
                diff = ", ".join(k for k in sorted(set(then) | set(now)) if then.get(k) != now.get(k))
            except ValueError:
                diff = "unknown settings"
            raise StaleDiscovery(f"the option discovery {path} was made with other settings than this run's "
                                 f"({diff}); {fix}")
        try:
            return cls.from_arrays(d)
        except (KeyError, ValueError, ZeroDivisionError) as err:
            raise files.DamagedFile(f"the option discovery {path} is incomplete ({err}); {fix}") from None


def quality_lines(env: str, quality: dict) -> list[str]:
    """A warning per option set that is not converged (``options.option_quality``): how many of its
    options, over the seeds, stop away from the exact options' terminating states or differ in
    length, and what to do."""
    lines = []
    for name, q in quality.items():
        bad = [(w, o) for w, row in enumerate(q["converged"]) for o, ok in enumerate(row) if not ok]
        if not bad:
            continue
        far = [q["terminal_distance"][w][o] for w, o in bad]
        worst = max((d for d in far if d is not None), default=None)
        total = sum(len(row) for row in q["converged"])
        lines.append(f"warning: {env}: {len(bad)} of {total} {name} options (over the seeds) are not converged "
                     f"against the exact options (terminating states up to "
                     f"{'an empty set' if worst is None else f'{worst:g} moves'} away, or a mean length off by "
                     "more than 10%); raise --options.steps, or use --options.solver exact")
    return lines


def fingerprint(cfg: EvaluateConfig, map_digest: str) -> str:
    """The settings a discovery depends on, as text: the map's content, k, the seeds and every
    setting of the SR, k-means and option stages."""
    return json.dumps({"map": map_digest, "k": cfg.k, "seeds": cfg.seeds, "seed": cfg.seed,
                       "sr": to_jsonable(cfg.sr), "kmeans": to_jsonable(cfg.kmeans),
                       "options": to_jsonable(cfg.options)}, sort_keys=True)


def map_digest(world) -> str:
    """SHA-256 of a map's layout (its shape and free cells): the map a run was made on."""
    free = np.ascontiguousarray(world.free, dtype=np.uint8)
    return hashlib.sha256(np.array(free.shape, np.int64).tobytes() + free.tobytes()).hexdigest()


def discover_options(world, cfg: EvaluateConfig, device, progress=None, stop=None) -> tuple[FoundOptions, np.ndarray]:
    """Option discovery for every seed of an evaluation (SR-options and Eigen-options): the found
    options and the SR (seeds, nstate, nstate)."""
    found = discover(world, cfg.k, cfg.sr, cfg.kmeans, cfg.options, nworld=cfg.seeds, seed=cfg.seed, device=device,
                     eigen_options=True, progress=progress, stop=stop)
    return FoundOptions.from_discovery(found), found.sr
