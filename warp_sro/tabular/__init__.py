"""The tabular algorithms: grid worlds, SR, k-means++, options, SMDP Q-learning, the protocol, ISO.

Arrays, a config and a device in, arrays out; no files, flags or figures; a long loop takes
``stop=``. ``gridworld``, ``sr``, ``kmeans``, ``options``, ``eigen``, ``discovery`` (SR -> sub-goals
-> options), ``smdp`` (the learners), ``evaluate`` (methods, configs, option sets, the learner
table), ``evaluator`` (the training and evaluation loop), ``paper`` (the paper's settings),
``incremental`` and ``incremental_baseline`` (Algorithm 1), ``finite`` and ``finite_envs``
(discovery on any finite gymnasium env)."""
