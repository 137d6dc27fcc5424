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
from warp_sro.tabular.discovery import Discovery, discover
from warp_sro.tabular.evaluate import EvaluateConfig, OptionSet, peers_of

STAGES = ("sr", "kmeans", "options", "option_quality")  # the timed stages of discovery, in seconds


class StaleDiscovery(files.DamagedFile):
    """A saved discovery made with other settings than the run's."""


@dataclasses.dataclass
class FoundOptions:
    """Per seed: the SR-options as an OptionSet (policy, beta (seeds, k, nstate); size_ratio is
    cluster size / mean size, AE's ratio), the sub-goal states they head for (seeds, k), the cluster
    sizes (seeds, k), the SR's relative error to the exact SR (seeds,), the wall time of each stage;
    and each peer's options (``peers``: {name: OptionSet}, size ratio 1) with the states they head
    for (``peer_subgoals``: {name: (seeds, k)}), Eigen-options first."""

    sr: OptionSet
    subgoals: np.ndarray
    sizes: np.ndarray
    sr_error: np.ndarray
    seconds: dict
    quality: dict = dataclasses.field(default_factory=dict)
    peers: dict = dataclasses.field(default_factory=dict)
    peer_subgoals: dict = dataclasses.field(default_factory=dict)

    @property
    def eigen(self) -> OptionSet:
        return self.peers["eigen"]

    @property
    def eigen_subgoals(self) -> np.ndarray:
        return self.peer_subgoals["eigen"]

    @classmethod
    def from_discovery(cls, found: Discovery) -> "FoundOptions":
        return cls(OptionSet.from_options(found.options, found.subgoals.sizes), found.subgoals.states,
                   found.subgoals.sizes, np.asarray(found.sr_error),
                   {k: float(found.seconds.get(k, 0.0)) for k in STAGES}, found.quality,
                   {n: OptionSet.from_options(o) for n, o in found.peers.items()}, dict(found.peer_subgoals))

    def sets(self) -> dict[str, OptionSet]:
        """The option sets by the names the methods use (``METHODS[m].option_set``)."""
        return {"sr": self.sr, **self.peers}

    # -- the file: the SR-options, then each peer's {name}_policy, {name}_beta, {name}_subgoals
    def arrays(self) -> dict:
        peers = {}
        for n, o in self.peers.items():
            peers.update({f"{n}_policy": o.policy, f"{n}_beta": o.beta, f"{n}_subgoals": self.peer_subgoals[n]})
        return {"sr_policy": self.sr.policy, "sr_beta": self.sr.beta, "sizes": self.sizes, "subgoals": self.subgoals,
                **peers, "sr_error": self.sr_error,
                "seconds": np.array([self.seconds.get(k, 0.0) for k in STAGES]),
                "quality": np.array(json.dumps(self.quality))}

    @classmethod
    def from_arrays(cls, d: dict) -> "FoundOptions":
        sizes = d["sizes"]
        ratio = (sizes.astype(np.float64) / sizes.astype(np.float64).mean(axis=1, keepdims=True)).astype(np.float32)
        names = [key[: -len("_policy")] for key in d if key.endswith("_policy") and key != "sr_policy"]
        if "eigen" not in names:
            raise KeyError("eigen_policy")
        peers = {n: OptionSet(d[f"{n}_policy"], d[f"{n}_beta"], np.ones(d[f"{n}_policy"].shape[:2], np.float32))
                 for n in names}
        return cls(OptionSet(d["sr_policy"], d["sr_beta"], ratio), d["subgoals"], sizes, d["sr_error"],
                   dict(zip(STAGES, (float(x) for x in d["seconds"]))), json.loads(str(d["quality"])), peers,
                   {n: d[f"{n}_subgoals"] for n in names})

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


def fingerprint(cfg: EvaluateConfig, map_digest: str, table: dict | None = None) -> str:
    """The settings a discovery depends on, as text: the map's content, k, the seeds, every setting
    of the SR, k-means and option stages, and the peers beyond Eigen-options that the methods name."""
    more = peers_of(cfg.methods, table)[1:]
    return json.dumps({"map": map_digest, "k": cfg.k, "seeds": cfg.seeds, "seed": cfg.seed,
                       "sr": to_jsonable(cfg.sr), "kmeans": to_jsonable(cfg.kmeans),
                       "options": to_jsonable(cfg.options), **({"peers": list(more)} if more else {})}, sort_keys=True)


def map_digest(world) -> str:
    """SHA-256 of a map's layout (its shape and free cells): the map a run was made on."""
    free = np.ascontiguousarray(world.free, dtype=np.uint8)
    return hashlib.sha256(np.array(free.shape, np.int64).tobytes() + free.tobytes()).hexdigest()


def discover_options(world, cfg: EvaluateConfig, device, progress=None, stop=None,
                     table: dict | None = None) -> tuple[FoundOptions, np.ndarray]:
    """Option discovery for every seed of an evaluation (SR-options, Eigen-options and the peers its
    methods name, ``peers_of``): the found options and the SR (seeds, nstate, nstate)."""
    found = discover(world, cfg.k, cfg.sr, cfg.kmeans, cfg.options, nworld=cfg.seeds, seed=cfg.seed, device=device,
                     peers=peers_of(cfg.methods, table), progress=progress, stop=stop)
    return FoundOptions.from_discovery(found), found.sr
