"""Options that leave the project: one documented file per option set, checked when it is loaded.

The file is a plain NumPy ``.npz`` (any NumPy reads it; no pickles):

- ``policy`` (K, nstate) int32: option k's action in state s (0 <= a < nactions);
- ``beta`` (K, nstate) int32: 1 where option k terminates in state s, else 0;
- ``subgoals`` (K,) int32: the state each option heads for (-1: none given);
- any further arrays the writer adds (e.g. ``potential`` (K, nstate) float32, ``cells`` (nstate, 2));
- ``metadata``: a JSON string: ``format`` ("warp-sro-options"), ``version`` (1), ``name`` (the
  option set: "sr", "eigen"), ``env`` (the map name or gymnasium id the options belong to),
  ``digest`` (SHA-256 of that map or env: ``discovery.map_digest``, ``finite.env_digest``),
  ``nstate``, ``nactions``, ``noptions``, ``arrays`` (the extra arrays' names) and whatever else the
  writer adds (``actions``: the action names, ``states``: how states are numbered, ...).

It is written atomically (``files.atomic``: a temporary file renamed into place) with fixed zip
times, so the same options give the same bytes. ``load_options`` refuses a damaged file, an
unknown format or version, arrays whose shapes or values disagree with the metadata, and, given
the env or map it is for, options that belong to another one."""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from warp_sro.runs import files
from warp_sro.runs.found_options import map_digest
from warp_sro.tabular import finite
from warp_sro.tabular.gridworld import NUM_ACTIONS, GridWorld

FORMAT = "warp-sro-options"
VERSION = 1
ARRAYS = ("policy", "beta", "subgoals")  # the arrays every file has, besides metadata


class OptionFileError(files.DamagedFile):
    """An options file that cannot be used: damaged, of an unknown version, or for another env."""


@dataclasses.dataclass
class OptionFile:
    """A loaded option set: policy, beta (K, nstate) int32; subgoals (K,) int32 (-1: none); name,
    env, digest, nstate, nactions from the metadata; arrays: the extra arrays; metadata: all of it."""

    policy: np.ndarray
    beta: np.ndarray
    subgoals: np.ndarray
    name: str
    env: str
    digest: str
    nstate: int
    nactions: int
    arrays: dict = dataclasses.field(default_factory=dict)
    metadata: dict = dataclasses.field(default_factory=dict)

    @property
    def noptions(self) -> int:
        return int(self.policy.shape[0])


def digest_of(target) -> tuple[str, str]:
    """(name, digest) of what options belong to: a GridWorld (``map_digest``), a finite gymnasium env
    (``finite.env_digest``) or a digest given as text (name: the digest's first 12 characters)."""
    if isinstance(target, GridWorld):
        return target.name, map_digest(target)
    if isinstance(target, str):
        if len(target) != 64 or any(c not in "0123456789abcdef" for c in target):
            raise ValueError(f"expect = {target!r}: give the GridWorld or gymnasium env the options are for, or its "
                             "SHA-256 digest (64 hex digits)")
        return target[:12], target
    return finite.env_name(target), finite.env_digest(target)


def save_options(path: str | Path, policy, beta, subgoals=None, *, name: str, env: str, digest: str, nactions: int,
                 arrays: dict | None = None, **metadata) -> Path:
    """Write an option set (see the module's docstring); returns the path. policy, beta (K, nstate);
    subgoals (K,) or None; arrays: extra arrays; metadata: extra JSON-able fields."""
    policy, beta = np.asarray(policy), np.asarray(beta)
    if policy.ndim != 2 or beta.shape != policy.shape:
        raise ValueError(f"policy and beta must be (K, nstate) alike, got {policy.shape} and {beta.shape}")
    k, nstate = policy.shape
    subgoals = np.full(k, -1) if subgoals is None else np.asarray(subgoals).reshape(-1)
    arrays = dict(arrays or {})
    clash = sorted(set(arrays) & {*ARRAYS, "metadata"})
    if clash:
        raise ValueError(f"extra arrays may not be named {', '.join(clash)}")
    meta = {"format": FORMAT, "version": VERSION, "name": str(name), "env": str(env), "digest": str(digest),
            "nstate": int(nstate), "nactions": int(nactions), "noptions": int(k), "arrays": sorted(arrays), **metadata}
    data = {"policy": policy.astype(np.int32), "beta": beta.astype(np.int32), "subgoals": subgoals.astype(np.int32),
            **{key: np.asarray(v) for key, v in arrays.items()}, "metadata": np.array(json.dumps(meta, sort_keys=True))}
    check(data, meta, Path(path))  # what is written can be read back
    return files.save_arrays(path, **data)  # fixed zip times: the same options give the same bytes


def check(d: dict, meta: dict, path: Path):
    """Refuse (OptionFileError) arrays whose shapes or values disagree with the metadata."""
    def bad(why):
        raise OptionFileError(f"options file {path}: {why}; write it again with warp_sro.runs.optionfile.save_options "
                              "(or rerun warp-sro subgoals)")

    for key in ("nstate", "nactions", "noptions"):
        if not isinstance(meta.get(key), int) or meta[key] < (0 if key == "noptions" else 1):
            bad(f"metadata {key} = {meta.get(key)!r} is not a count")
    k, n, na = meta["noptions"], meta["nstate"], meta["nactions"]
    for key, shape in (("policy", (k, n)), ("beta", (k, n)), ("subgoals", (k,))):
        if key not in d:
            bad(f"no {key} array")
        a = d[key]
        if a.shape != shape or a.dtype.kind not in "iu":
            bad(f"{key} is {a.dtype} {a.shape}, expected integers {shape} (noptions = {k}, nstate = {n})")
    if d["policy"].size and (d["policy"].min() < 0 or d["policy"].max() >= na):
        bad(f"policy holds actions {d['policy'].min()}..{d['policy'].max()}, outside 0..{na - 1}")
    if not np.isin(d["beta"], (0, 1)).all():
        bad("beta holds values other than 0 and 1")
    if d["subgoals"].size and (d["subgoals"].min() < -1 or d["subgoals"].max() >= n):
        bad(f"subgoals hold states outside -1..{n - 1}")
    missing = [a for a in meta.get("arrays", []) if a not in d]
    if missing:
        bad(f"the arrays {', '.join(missing)} named in its metadata are missing")


# What an options file may hold beyond its arrays' sizes (npy headers, and the extra arrays' room):
# members that would decompress to more are refused before they are read (a zip bomb, or not ours).
HEADER_BYTES = 4096
EXTRA_BYTES = 64 * 2**20
METADATA_BYTES = 2**20


def _read_members(path: Path, fix: str) -> tuple[dict, dict]:
    """(metadata, arrays) of an options file, each member's size checked against the metadata
    before it is decompressed."""
    def damaged(why):
        return files.DamagedFile(f"the options file {path} is damaged ({why}); {fix}")

    try:
        z = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise damaged(f"{type(err).__name__}: {err}") from None
    with z:
        members = {i.filename[:-4]: i for i in z.infolist() if i.filename.endswith(".npy")}
        info = members.get("metadata")
        if info is None or info.file_size > METADATA_BYTES:
            raise OptionFileError(f"{path} is not a warp-sro options file (no JSON metadata); {fix}")

        def array(name):
            try:
                return np.lib.format.read_array(io.BytesIO(z.read(members[name])), allow_pickle=False)
            except Exception as err:  # BadZipFile (a CRC error), ValueError (not npy, or pickled)
                raise damaged(f"{name}: {type(err).__name__}: {err}") from None

        try:
            meta = json.loads(str(array("metadata")))
        except ValueError:
            meta = None
        if not isinstance(meta, dict):
            raise OptionFileError(f"{path} is not a warp-sro options file (no JSON metadata); {fix}")
        counts = [meta.get(k) for k in ("noptions", "nstate")]
        if not all(type(c) is int and c >= 0 for c in counts):
            return meta, {}  # check() names the bad count
        k, n = counts
        room = {"policy": 8 * k * n, "beta": 8 * k * n, "subgoals": 8 * k}
        extra = 0
        for name, i in members.items():
            limit = room.get(name, EXTRA_BYTES) + HEADER_BYTES
            extra += i.file_size if name not in room and name != "metadata" else 0
            if i.file_size > limit or extra > EXTRA_BYTES:
                raise OptionFileError(f"options file {path}: {name} would decompress to {i.file_size:,} bytes, more "
                                      f"than its metadata allows ({limit:,}: noptions {k}, nstate {n}); {fix}")
        return meta, {name: array(name) for name in members if name != "metadata"}


def _sizes_of(target) -> tuple[int, int] | None:
    """(nstate, nactions) of a GridWorld or finite env; None for a digest given as text."""
    if isinstance(target, GridWorld):
        return target.nstate, NUM_ACTIONS
    if isinstance(target, str):
        return None
    nstate, nactions, _, _ = finite.check_spaces(target)
    return nstate, nactions


def load_options(path: str | Path, expect=None) -> OptionFile:
    """The option set in ``path``, checked (see the module's docstring). expect: the GridWorld, finite
    gymnasium env or digest the options must belong to (None: not checked)."""
    path = Path(path)
    fix = "write it again (rerun warp-sro subgoals)"
    if not path.is_file():
        raise FileNotFoundError(f"no options file at {path}")
    meta, d = _read_members(path, fix)
    if meta.get("format") != FORMAT:
        raise OptionFileError(f"{path} is not a warp-sro options file (format {meta.get('format')!r})")
    if type(meta.get("version")) is not int or meta["version"] != VERSION:
        raise OptionFileError(f"{path} is an options file of version {meta.get('version')!r}; this warp-sro reads "
                              f"version {VERSION}: use the warp-sro that wrote it, or {fix}")
    lacking = [key for key in ("name", "env", "digest") if not isinstance(meta.get(key), str)]
    if lacking:
        raise OptionFileError(f"options file {path}: its metadata has no {', '.join(lacking)} (text); {fix}")
    check(d, meta, path)
    if expect is not None:
        name, digest = digest_of(expect)
        if meta.get("digest") != digest:
            raise OptionFileError(f"{path.name} belongs to {meta.get('env')} (digest {str(meta.get('digest'))[:12]}...); "
                                  f"this env is {name} (digest {digest[:12]}...): load the options made for {name}, "
                                  f"or make them with warp-sro subgoals")
        sizes = _sizes_of(expect)
        if sizes is not None and sizes != (meta["nstate"], meta["nactions"]):
            raise OptionFileError(f"{path.name} holds options over {meta['nstate']} states and {meta['nactions']} "
                                  f"actions; {name} has {sizes[0]} and {sizes[1]} (the file's metadata was edited?); "
                                  f"{fix}")
    extra = {key: d[key] for key in d if key not in ARRAYS}
    return OptionFile(d["policy"].astype(np.int32), d["beta"].astype(np.int32), d["subgoals"].astype(np.int32),
                      str(meta["name"]), str(meta["env"]), str(meta["digest"]), meta["nstate"], meta["nactions"],
                      extra, meta)
