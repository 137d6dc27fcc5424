"""Sweep specs of the robustness study, shipped with the package (``warp-sro sweep SPEC``):

- ``tie_cap``: the greedy tie rule x the evaluation cap at the paper's full protocol;
- ``axes``: one setting at a time around the paper's (SR discount, e, k);
- ``incremental``: Incremental Successor Options over horizons x episodes x two maps;
- ``fetch_seeds``: Deep Successor Options at 8,192 worlds over 5 seeds;
- ``e_by_k``: the README's example sweep, e x k on grid-1.

``path(name)`` is the spec's file."""

from importlib import resources

NAMES = ("tie_cap", "axes", "incremental", "fetch_seeds", "e_by_k")


def path(name: str) -> str:
    if name not in NAMES:
        raise ValueError(f"no study {name!r}; the studies are {', '.join(NAMES)}")
    return str(resources.files(__name__).joinpath(f"{name}.toml"))
