"""Many models on one grid: every (sample, point) case of a sampled study in one batch.
The probabilistic maps, the sensitivity indices and the robust tuner run their cases here,
through the same preparation and run loop as every other command.

Cases are ordered sample-major: case ``s * n_points + k`` is sample ``s`` at point ``k``, so
a chunk of consecutive cases is a run of whole or partial samples, and a result never
depends on how the cases were split into chunks, threads or machines.
"""
from __future__ import annotations

import numpy as np

from .. import validation as v
from ..models.parameters import Parameters
from ..core.simulation import Cases, SimSettings, prepare, run_cases


class SampledBatch:
    """The prepared cases of ``len(models)`` models at the same ``n_points`` points."""

    def __init__(self, cases: Cases, n_samples: int, n_points: int):
        self.cases = cases
        self.n_samples, self.n_points = n_samples, n_points

    @property
    def size(self) -> int:
        return self.n_samples * self.n_points

    def grid(self, values) -> np.ndarray:
        """A per-case array as ``(n_samples, n_points)``."""
        return np.asarray(values).reshape(self.n_samples, self.n_points)


def prepare_samples(rpm, wob, models, *, control=None, init="rest",
                    settings: SimSettings | None = None, controls=None) -> SampledBatch:
    """Rows of every model in ``models`` (a sequence of Parameters) at every (rpm, wob)
    point (broadcast). ``controls`` (one law per point, as in
    :func:`stickslip.core.simulation.prepare`) replaces ``control`` where the points differ in
    gains (a tuned map's per-point gains, the robust tuner's candidates; the same for every
    model). Every model must discretise to the same chain (a geometry string's sampled
    length that changes its element count is refused: the engine runs one chain size per
    batch)."""
    models = list(models)
    if not models:
        raise v.InputError("samples must hold at least one model")
    for m in models:
        if not isinstance(m, Parameters):
            raise v.InputError(f"samples must be Parameters, got {type(m).__name__}")
    sizes = {m.chain().inertia.size for m in models}
    if len(sizes) > 1:
        raise v.InputError("the sampled models discretise to different chains (a sampled "
                           "section length changes its element count); give the section an "
                           "explicit element count")
    parts = [prepare(rpm, wob, control=control, params=m, init=init, settings=settings,
                     controls=controls) for m in models]
    return SampledBatch(Cases.concat(parts), len(models), len(parts[0]))


def run_samples(batch: SampledBatch, settings: SimSettings | None = None, *, todo=None,
                chunk_size=None, on_chunk=None, workers=None, executor=None):
    """Run a :class:`SampledBatch`: ``(out, status, metrics)`` as
    :func:`stickslip.core.simulation.run_cases` (per case, sample-major)."""
    settings = SimSettings() if settings is None else settings
    return run_cases(batch.cases, settings, todo=todo, chunk_size=chunk_size,
                     on_chunk=on_chunk, workers=workers, executor=executor)
