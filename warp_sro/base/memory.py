"""Memory estimates checked before a run starts: the bytes of each array a run allocates, by
phase, against what is free where it lives (the GPU's free memory; the host's available memory).

A run is a sequence of phases (option discovery, then the learners' training); what one phase
allocates is freed before the next, so each phase is checked on its own, and a run whose largest
phase does not fit is refused before anything is allocated, with the estimate, the memory free,
and the setting to lower. On the CPU, "device" and host parts share the host's memory.
"""

from __future__ import annotations

import dataclasses
import os
import time

from warp_sro.base import device as _device
from warp_sro.base.config import ConfigError

# Below this many device bytes the GPU's free memory is not queried: the query waits for the
# device (0.15 s a call on an H100 while other kernels run), and an allocation this small that
# still does not fit fails at Warp's allocation, which names the bytes it wanted.
DEVICE_QUERY_ABOVE = 256 * 2**20

# Arrays of one SMDP learner besides its Q table and visit counts (warp_sro.tabular.smdp.SMDPLearners):
# 11 int32/float32 state fields (state, option, opt_start, opt_return, opt_discount, opt_steps,
# episode_steps, last_option, rng, decisions, option_picks), the evaluation's return and steps,
# and the task (start, goal, optset, nopt, scheme, ratio): 4 bytes each.
LEARNER_STATE_FIELDS = 11
LEARNER_OTHER_FIELDS = 2 + 6
# Evaluations a GPU evaluator queues ahead (warp_sro.tabular.evaluate.WINDOW), each a page-locked host
# buffer of one float32 per learner.
EVAL_WINDOW = 16


def host_available() -> int:
    """Bytes of host memory available (Linux's MemAvailable, else the free physical pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


_ASKED: dict = {}  # GPU -> (when, free bytes): the driver's answer, for ASK_AGAIN_AFTER seconds
ASK_AGAIN_AFTER = 5.0


def device_available(device) -> int:
    """Bytes free on a device: the GPU's free memory (its total where Warp cannot tell), or the
    host's available memory for the CPU. A GPU is asked at most once every ``ASK_AGAIN_AFTER``
    seconds: a job's checks ask several times before it allocates anything, and on an H200 the
    checks of grid-3 and grid-4 (two questions each) took 0.42 s a grid."""
    dev = _device.get(device)
    if not dev.is_cuda:
        return host_available()
    when, free = _ASKED.get(dev.alias, (-1e9, 0))
    if time.monotonic() - when > ASK_AGAIN_AFTER:
        free = int(getattr(dev, "free_memory", 0) or dev.total_memory)
        _ASKED[dev.alias] = (time.monotonic(), free)
    return free


@dataclasses.dataclass(frozen=True)
class Part:
    """One array (or group of arrays) of a phase: what it is (with its shape), where it lives
    ("device" or "host"), its bytes, and the settings that make it smaller (the first is the one
    a refusal names)."""

    what: str
    where: str
    nbytes: int
    lower: tuple[str, ...]


def size(nbytes: float) -> str:
    """Bytes as GiB (one decimal) from 1 GiB up, else MiB."""
    return f"{nbytes / 2**30:,.1f} GiB" if nbytes >= 2**30 else f"{nbytes / 2**20:,.1f} MiB"


def _setting(cfg, name: str):
    value = cfg
    for part in name.split("."):
        value = getattr(value, part, None)
    return value


def check(phases: dict[str, list[Part]], device, cfg):
    """Refuse (``ConfigError``) the first phase that does not fit, naming its estimate, its largest
    parts, the memory free and the setting to lower (its value read from the config ``cfg``). The
    GPU is asked for its free memory only when a phase needs more than ``DEVICE_QUERY_ABOVE``
    there."""
    dev = _device.get(device)
    have: dict[str, int] = {}

    def free(where: str) -> int:
        if where not in have:
            have[where] = host_available() if where == "host" else device_available(dev)
        return have[where]

    for phase, parts in phases.items():
        if dev.is_cuda:
            groups = {"device": [p for p in parts if p.where == "device"], "host": [p for p in parts if p.where == "host"]}
        else:  # one memory holds both
            groups = {"host": list(parts)}
        for where, group in groups.items():
            need = sum(p.nbytes for p in group)
            if need == 0 or (where == "device" and need < DEVICE_QUERY_ABOVE):
                continue
            if need <= free(where):
                continue
            group = sorted(group, key=lambda p: -p.nbytes)
            top = group[0]
            name = str(dev) if where == "device" else ("the host" if dev.is_cuda else str(dev))
            shown = "; ".join(f"{p.what} {size(p.nbytes)}" for p in group[:3] if p.nbytes >= need / 100)
            rest = ", ".join(f"--{s.replace('_', '-')}" for s in top.lower[1:])
            field = top.lower[0]
            raise ConfigError(field, _setting(cfg, field), f"the run needs about {size(need)} on {name} {phase} "
                              f"({shown}), but {size(free(where))} are free there; lower "
                              f"--{field.replace('_', '-')}" + (f" (or {rest})" if rest else ""))


def evaluation(nstate: int, methods: int, option_methods: int, seeds: int, pairs: int, k: int, evals: int,
               restarts: int, cuda: bool, peers: tuple = ("eigen",)) -> dict[str, list[Part]]:
    """The phases of an evaluation (``warp_sro.jobs.evaluate``) and their arrays, in bytes.

    Discovery (``warp_sro.tabular.discovery.discover``), for ``seeds`` worlds of ``nstate`` states:
    the SR (seeds, n, n) float32 on the device and its copy on the host; k-means's centres, sums
    and transposed centres (seeds x restarts, k, n) float32 and the cosines (seeds, k, n) float64;
    the option learner's Q (seeds, (1 + peers) k, n, 5) float32 and potentials (seeds, (1 + peers) k,
    n) float32 (SR-options and each peer's: Eigen-options, ...); on the host the exact SR ((n, n)
    float64: P, I - gamma P, its inverse), the Laplacian's eigenvectors (W, L, its eigenvectors) and
    the all-pairs distances (n, n) int32; betweenness's breadth-first levels (8 x (n, n) float64).

    Training (``warp_sro.tabular.smdp.SMDPLearners``), L = methods x seeds x pairs learners, K = k where a
    method uses options (else 1: the padding of ``stack_option_sets``): Q (L, n, 5 + K) float32,
    visits (L, n) int32 and 19 four-byte fields per learner on the device; on the host the
    checkpoints' copy of the learners' state (the same Q, visits and 11 fields), every learner's
    greedy return at each evaluation (evals, L) float32, and on a GPU the evaluation window's
    page-locked buffers (16, L) float32.
    """
    n, s = int(nstate), int(seeds)
    K = int(k) if option_methods else 1
    L = int(methods) * s * int(pairs)
    sr = Part(f"the SR ({s} seeds x {n:,}^2 float32)", "device", s * n * n * 4, ("seeds", "env"))
    discovery = [
        sr,
        dataclasses.replace(sr, what=f"its copy on the host ({s} x {n:,}^2 float32)", where="host"),
        Part("k-means", "device", s * int(restarts) * int(k) * n * 4 * 3 + s * int(k) * n * 8,
             ("seeds", "kmeans.restarts", "k")),
        Part("the options' Q tables and potentials", "device", s * (1 + len(peers)) * int(k) * n * (5 + 1) * 4,
             ("seeds", "k")),
        Part(f"the exact SR and the Laplacian's eigenvectors (6 x {n:,}^2 float64) and distances", "host",
             6 * n * n * 8 + n * n * 4, ("env",)),
    ]
    if "betweenness" in peers:
        discovery.append(Part(f"betweenness's breadth-first levels (8 x {n:,}^2 float64)", "host", 8 * n * n * 8,
                              ("env", "methods")))
    q = L * n * (5 + K) * 4
    visits = L * n * 4
    lower = ("pairs", "seeds", "methods")
    what = f"{methods} methods x {s} seeds x {int(pairs):,} pairs = {L:,} learners"
    training = [
        Part(f"the learners' Q tables ({what} x {n:,} states x (5 + {K}) float32)", "device", q, lower),
        Part("their visit counts and state", "device", visits + L * (LEARNER_STATE_FIELDS + LEARNER_OTHER_FIELDS) * 4,
             lower),
        Part("the checkpoints' copy of the learners", "host", q + visits + L * LEARNER_STATE_FIELDS * 4, lower),
        Part(f"the greedy returns ({int(evals):,} evaluations x {L:,} learners float32)", "host",
             int(evals) * L * 4, ("evals", *lower)),
    ]
    if cuda:
        training.append(Part("the evaluation window's host buffers", "host", EVAL_WINDOW * L * 4, lower))
    return {"while it discovers the options": discovery, "while the learners train": training}


def check_evaluation(cfg, nstate: int, table: dict, k: int, peers: tuple = ("eigen",)):
    """``check`` of an evaluation's phases (``evaluation``) for an evaluate config ``cfg`` (its
    methods, seeds, pairs, evals, kmeans.restarts and device) on a map of ``nstate`` states;
    ``table``: the methods by name (``option_set`` None: actions only); ``k``: options per set;
    ``peers``: the option sets discovered beside the SR-options."""
    dev = _device.get(cfg.device)
    option_methods = sum(table[m].option_set is not None for m in cfg.methods)
    phases = evaluation(nstate, len(cfg.methods), option_methods, cfg.seeds, cfg.pairs, k, cfg.evals,
                        cfg.kmeans.restarts, dev.is_cuda, tuple(peers))
    check(phases, dev, cfg)
