"""warp_sro: Successor Options (Ramesh, Tomar & Ravindran, IJCAI 2019) as batched Warp kernels.

Stages, one module each: ``gridworld`` (maps, batched step), ``sr`` (successor representation),
``kmeans`` (k-means++ sub-goals), ``options`` (option policies), ``eigen`` (eigen-options),
``smdp`` (the evaluation learner), ``incremental`` (Algorithm 1), ``fetch`` (Deep Successor Options).
"""

__version__ = "0.1.0"
