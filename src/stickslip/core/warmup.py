"""Compile the kernels ahead of the runs that need them (``stickslip warmup``).

A kernel is compiled for one composition of parts (a string, a bit law, a controller with
its estimator, a stepper) when a run first needs it, and cached on disk
(:mod:`stickslip.engine.cache`). :func:`run` compiles a set of compositions in worker
processes on all cores, each by a short run of a case that uses it (so what is compiled is
exactly what a real run loads); :func:`status` reads the cache's index and says which are
there. The compositions (:func:`compositions`): by default those of the study, the README
and the explorer (both strings, the config's bit law); ``every`` (``--all``): every controller,
estimator and stepper on both strings, for every bit law.
"""
from __future__ import annotations

import copy
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

#: the tops a composition can have: imposed speed, the study's PD law (measured or
#: observed bit speed), the field controllers
PD_TOPS = ("imposed", "pd", "pd-observed")
#: the field controllers' steppers on the lumped string: RK4 or IMEX (the choice "auto"
#: makes per case); on a chain "auto" takes RODAS3, and an --integrator choice the others
FIELD_STEPPERS = ("rk4", "imex")
FIELD_CHAIN_STEPPERS = ("implicit",) + FIELD_STEPPERS
#: the chain's steppers under imposed speed or the PD law
CHAIN_STEPPERS = ("implicit", "rk4")


@dataclass(frozen=True)
class Composition:
    """One kernel: ``string`` lumped or chain, ``law`` a bit law's name, ``top`` imposed,
    pd, pd-observed or a field controller's name, ``stepper`` rk4, implicit or imex."""

    string: str
    law: str
    top: str
    stepper: str

    @property
    def name(self) -> str:
        return f"{self.string}/{self.law}/{self.top}/{self.stepper}"


def _field_tops() -> tuple:
    from ..parts.controllers import field_controllers
    return tuple(field_controllers())


def _tops_and_steppers(string: str, every: bool):
    """(top, stepper) pairs of a string: those "auto" picks, and with ``every`` the ones
    an ``--integrator`` choice reaches too."""
    pairs = []
    for top in PD_TOPS:
        if string == "lumped":
            pairs.append((top, "rk4"))  # the lumped string runs on RK4
        else:
            pairs += [(top, s) for s in (CHAIN_STEPPERS if every else CHAIN_STEPPERS[:1])]
    field = FIELD_STEPPERS
    if string == "chain":
        field = FIELD_CHAIN_STEPPERS if every else FIELD_CHAIN_STEPPERS[:1]
    pairs += [(top, s) for top in _field_tops() for s in field]
    return pairs


def compositions(every: bool = False, law: str | None = None) -> list[Composition]:
    """The compositions :func:`run` compiles: ``law`` (default the study's) on both strings,
    its common tops and steppers; ``every``: every top and stepper for every bit law."""
    from ..models.bitrock import LAWS
    laws = list(LAWS) if every else [law or "tanh_rational"]
    return [Composition(s, lw, top, st) for lw in laws for s in ("lumped", "chain")
            for top, st in _tops_and_steppers(s, every)]


# --- compiling one composition -------------------------------------------------------------

def _params(comp: Composition):
    from ..models.bitrock import LAWS
    from ..models.parameters import Parameters
    law = LAWS[comp.law]()
    if comp.string == "lumped":
        return Parameters(bit_rock=law)
    from ..app.compute import examples
    base = Parameters.from_toml(next(p for p in examples() if p.name == "short_well_2km.toml"))
    return Parameters(string=base.string, bit_rock=law)


def _control(comp: Composition):
    from ..control.controllers import ControlLaw, get_strategy
    if comp.top == "imposed":
        return None
    if comp.top in ("pd", "pd-observed"):
        bit = "observed" if comp.top == "pd-observed" else "measured"
        return ControlLaw(kP1=1e4, kD1=300.0, kW=1.0, wob_source="bit", bit_speed=bit)
    return get_strategy(comp.top).law()


def compile_one(comp: Composition) -> dict:
    """Compile ``comp`` by a short run of one case on it: ``{name, seconds, cached}``
    (``cached``: it was on disk already)."""
    from ..core.simulation import SimSettings, prepare, run_cases
    t0 = time.perf_counter()
    was = comp.name in _compiled_names()
    settings = SimSettings(duration=0.05, integrator=comp.stepper)
    cases = prepare([60.0], [245.0], control=_control(comp), params=_params(comp),
                    settings=settings)
    run_cases(cases, settings, workers=1)
    return {"name": comp.name, "seconds": time.perf_counter() - t0, "cached": was}


def run(every: bool = False, workers: int | None = None, on_done=None,
        law: str | None = None) -> list[dict]:
    """Compile :func:`compositions` in ``workers`` processes (default: every core); each
    result ``{name, seconds, cached}`` in the order they finish, passed to
    ``on_done(result, done, total)`` as it comes."""
    todo = compositions(every, law)
    workers = max(1, min(len(todo), workers or os.cpu_count() or 1))
    done = []
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: no forked threads
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        futures = [pool.submit(compile_one, c) for c in todo]
        for f in as_completed(futures):
            done.append(f.result())
            if on_done is not None:
                on_done(done[-1], len(done), len(todo))
    except BaseException:  # Ctrl-C: stop now; what is compiled is in the cache already
        _stop(pool)
        raise
    pool.shutdown()
    return done


def _stop(pool):
    """End the pool without waiting for the compilations under way."""
    processes = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        p.terminate()


# --- what is compiled ----------------------------------------------------------------------

def _type_name(ty) -> str:
    """The part name of a record's numba type (its class knows its part)."""
    cls = getattr(ty, "instance_class", None)
    part = getattr(cls, "part", None)
    return getattr(part, "method", "") or getattr(part, "name", "")


def _composition_of(sig) -> str | None:
    """The composition name of a signature of the kernel's entry (its first argument is
    the loop's type: one record type per role)."""
    loop = sig[0]
    fields = dict(zip(loop.instance_class._fields, loop.types))
    string = _type_name(fields["string"])
    law = _type_name(dict(zip(fields["bit"].instance_class._fields, fields["bit"].types))["law"])
    top = _type_name(fields["top"])
    if _type_name(fields["estimator"]) == "observer":
        top += "-observed"
    return f"{string}/{law}/{top}/{_type_name(fields['stepper'])}"


def _compiled_names() -> set:
    from ..engine import kernel
    cache = getattr(kernel._entry, "_cache", None)
    if cache is None:
        return set()
    # the index in this moment's cache folder (the entry's own cache object keeps the
    # folder of when it was made)
    from ..engine.cache import cache_dir
    index_file = copy.copy(cache._cache_file)
    index_file._index_path = str(cache_dir() / Path(index_file._index_path).name)
    index = index_file._load_index()
    current = cache._index_key(None, kernel._entry.targetctx.codegen())[1:]
    names = set()
    for key in index:
        if key[1:] == current:
            name = _composition_of(key[0])
            if name:
                names.add(name)
    return names


def status(every: bool = False, law: str | None = None) -> dict:
    """``{"cache_dir", "compiled", "missing"}``: the cache folder of this installation, the
    compositions of :func:`compositions` found compiled there and those that are not."""
    from ..engine.cache import cache_dir
    have = _compiled_names()
    names = [c.name for c in compositions(every, law)]
    return {"cache_dir": str(cache_dir()), "compiled": [n for n in names if n in have],
            "missing": [n for n in names if n not in have]}
