"""The run infrastructure: files, run folders, checkpoints, recordings, tracking, results, sharding.

``files`` (atomic writes, the writer pool), ``runfolder`` (locking, status.json, ``--force`` and
``--resume``), ``interrupts`` (signals to safe points), ``checkpoint`` (time-based, off the training
path), ``recording`` (run.rrd, metrics.csv), ``tracking`` (TensorBoard, W&B), ``results`` (reading
runs and sweeps back), ``numbers`` (what compare reads of a summary), ``sharding`` (Ray workers),
``optionfile`` and ``found_options`` (options written for other agents, and the fingerprinted
discovery a run reuses). Imports the algorithms below it, never a job."""
