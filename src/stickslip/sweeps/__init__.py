"""Sweeps over many cases, all through :func:`stickslip.core.simulation.simulate_batch`'s
run loop: stability maps with checkpoints (:mod:`.maps`, :mod:`.checkpoint`), gain tuning
(:mod:`.tuning`), sampled ensembles (:mod:`.ensembles`) and what is built on them
(probabilistic maps, Sobol' sensitivity, robust gains), and the strategies' scoreboard
(:mod:`.compare`). docs/model.md §8-§10, §15, §16."""
