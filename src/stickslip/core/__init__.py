"""The simulation core: the batch entry points (:mod:`.simulation`: ``run_batch``,
``simulate_batch``, ``simulate``), the metrics (:mod:`.metrics`), the result objects
(:mod:`.results`), the memory budget, executors and clusters, and the self-check. The
compiled engine itself is :mod:`stickslip.engine`."""
