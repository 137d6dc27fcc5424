"""Statistics and verdicts: means, intervals, t quantiles, the bootstrap, the paper's claim, the study.

``stats`` (every mean, standard error, paired difference and "±"), ``t_table`` (its 95 % t
quantiles), ``bootstrap`` (stratified intervals, probability of improvement, profiles),
``verdicts`` (the paper's claim read from results), ``study`` and ``study_fetch`` (the study's
verdicts over sweeps). Imports only the base."""
