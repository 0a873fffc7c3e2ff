"""The simulation core: the compiled engine (:mod:`.engine`) and its integrators
(:mod:`.integrators`, :mod:`.imex`), the per-case rows (:mod:`.cases`), the batch entry
point (:mod:`.simulation`) run in chunks on any executor (:mod:`.cluster`) within a memory
budget (:mod:`.budget`), the severity metrics (:mod:`.metrics`), results
(:mod:`.results`) and the numerical self-checks (:mod:`.selfcheck`). docs/model.md §6, §11, §13.7."""
