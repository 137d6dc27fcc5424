"""warp_sro: Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) as batched Warp kernels.

Stages, one module each: ``gridworld`` (maps, batched step), ``sr`` (successor representation),
``kmeans`` (k-means++ sub-goals), ``options`` (option policies), ``eigen`` (eigen-options),
``smdp`` (the evaluation learner), ``incremental`` (Algorithm 1), ``fetch`` (Deep Successor Options).
"""

__version__ = "0.1.0"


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
