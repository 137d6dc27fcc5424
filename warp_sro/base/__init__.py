"""The base: settings and their checks, devices, progress and stop tokens, memory estimates, colours.

``config`` (settings' checks, config <-> dict/file), ``device``, ``loops`` and ``stop`` (Repeater,
Progress, the stop token), ``memory`` (the estimate checked before a run), ``palette``. Imports only
the kernels."""
