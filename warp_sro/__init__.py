"""warp_sro: Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) as batched Warp kernels.

The folders are the layers, each importing only those before it: ``kernels`` (Warp kernels),
``base`` (settings, devices), ``analysis`` (statistics, verdicts), ``tabular`` (the algorithms, a
module a stage: ``gridworld``, ``sr``, ``kmeans``, ``options``, ``eigen``, ``smdp``, ``evaluate``,
``incremental``), ``envs`` (gymnasium envs), ``fetch`` (Deep Successor Options), ``runs`` (run
folders, checkpoints, recordings, results), ``figures``, ``jobs`` (the commands) and ``cli``.

The main steps are importable from here (loaded on first use, so ``import warp_sro`` is light):

    world = warp_sro.load_map("grid-1")
    psi = warp_sro.learn_sr(world, warp_sro.SRConfig(), nworld=2, device="cpu")   # (2, n, n) wp.array
    goals = warp_sro.find_subgoals(psi, k=4)                                        # Subgoals
    options = warp_sro.learn_options(world, warp_sro.subgoal_potential(psi, goals.states))
    result = warp_sro.run_evaluation(world, warp_sro.EvaluateConfig(...), {"sr": warp_sro.OptionSet...})
"""

__version__ = "0.2.0"

# The layers: the folders of warp_sro/ (kernels/ is installed as warp_sro.kernels), lowest first; a
# module imports from its own folder and those before it (tests/test_layers.py; tools/layout.py
# writes the README's and docs/architecture.md's layout from them).
LAYERS = ("kernels", "base", "analysis", "tabular", "envs", "fetch", "runs", "figures", "jobs", "cli")

# public name -> (module, attribute)
_API = {
    "load_map": ("tabular.gridworld", "load"), "GridWorld": ("tabular.gridworld", "GridWorld"),
    "SRConfig": ("tabular.sr", "SRConfig"), "learn_sr": ("tabular.sr", "learn_sr"), "exact_sr": ("tabular.sr", "exact_sr"),
    "KMeansConfig": ("tabular.kmeans", "KMeansConfig"), "find_subgoals": ("tabular.kmeans", "find_subgoals"),
    "OptionConfig": ("tabular.options", "OptionConfig"), "Options": ("tabular.options", "Options"),
    "learn_options": ("tabular.options", "learn_options"), "subgoal_potential": ("tabular.options", "subgoal_potential"),
    "eigen_potentials": ("tabular.eigen", "eigen_potentials"),
    "discover": ("tabular.discovery", "discover"), "Discovery": ("tabular.discovery", "Discovery"),
    "SMDPConfig": ("tabular.smdp", "SMDPConfig"),
    "EvaluateConfig": ("tabular.evaluate", "EvaluateConfig"), "OptionSet": ("tabular.evaluate", "OptionSet"),
    "Method": ("tabular.evaluate", "Method"), "METHODS": ("tabular.evaluate", "METHODS"),
    "run_evaluation": ("tabular.evaluator", "run_evaluation"),
    "IncrementalConfig": ("tabular.incremental", "IncrementalConfig"),
}
__all__ = sorted(_API) + ["__version__"]


def __getattr__(name):
    if name in _API:
        import importlib

        mod, attr = _API[name]
        return getattr(importlib.import_module(f"warp_sro.{mod}"), attr)
    raise AttributeError(f"module 'warp_sro' has no attribute {name!r}")


def _map_kernels_from_checkout():
    """Installed, ``warp_sro.kernels`` is the top-level ``kernels/`` folder (a package-dir mapping).
    Run from a source checkout on PYTHONPATH without installing, map it here the same way."""
    import importlib.util
    import sys
    from pathlib import Path

    if "warp_sro.kernels" in sys.modules or importlib.util.find_spec("warp_sro.kernels") is not None:
        return
    folder = Path(__file__).resolve().parent.parent / "kernels"
    spec = importlib.util.spec_from_file_location("warp_sro.kernels", folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    if spec is None:
        return
    module = importlib.util.module_from_spec(spec)
    sys.modules["warp_sro.kernels"] = module
    spec.loader.exec_module(module)


_map_kernels_from_checkout()
