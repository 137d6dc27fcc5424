"""warp_sro: Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) as batched Warp kernels.

Stages, one module each: ``gridworld`` (maps, batched step), ``sr`` (successor representation),
``kmeans`` (k-means++ sub-goals), ``options`` (option policies), ``eigen`` (eigen-options),
``smdp`` (the evaluation learner), ``evaluate`` (the paper's protocol), ``incremental``
(Algorithm 1), ``fetch`` (Deep Successor Options). Jobs (run folders) are ``warp_sro.jobs``.

The main steps are importable from here (loaded on first use, so ``import warp_sro`` is light):

    world = warp_sro.load_map("grid-1")
    psi = warp_sro.learn_sr(world, warp_sro.SRConfig(), nworld=2, device="cpu")   # (2, n, n) wp.array
    goals = warp_sro.find_subgoals(psi, k=4)                                        # Subgoals
    options = warp_sro.learn_options(world, warp_sro.subgoal_potential(psi, goals.states))
    result = warp_sro.run_evaluation(world, warp_sro.EvaluateConfig(...), {"sr": warp_sro.OptionSet...})
"""

__version__ = "0.2.0"

# public name -> (module, attribute)
_API = {
    "load_map": ("gridworld", "load"), "GridWorld": ("gridworld", "GridWorld"),
    "SRConfig": ("sr", "SRConfig"), "learn_sr": ("sr", "learn_sr"), "exact_sr": ("sr", "exact_sr"),
    "KMeansConfig": ("kmeans", "KMeansConfig"), "find_subgoals": ("kmeans", "find_subgoals"),
    "OptionConfig": ("options", "OptionConfig"), "Options": ("options", "Options"),
    "learn_options": ("options", "learn_options"), "subgoal_potential": ("options", "subgoal_potential"),
    "eigen_potentials": ("eigen", "eigen_potentials"),
    "discover": ("pipeline", "discover"), "Discovery": ("pipeline", "Discovery"),
    "SMDPConfig": ("smdp", "SMDPConfig"),
    "EvaluateConfig": ("evaluate", "EvaluateConfig"), "OptionSet": ("evaluate", "OptionSet"),
    "Method": ("evaluate", "Method"), "METHODS": ("evaluate", "METHODS"),
    "run_evaluation": ("evaluator", "run_evaluation"),
    "IncrementalConfig": ("incremental", "IncrementalConfig"),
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
