"""What a part of the closed loop is, and how the engine calls its compiled code.

A **part** is one piece of the drill-string's closed loop: the string, a bit-rock law, the
weight-on-bit actuator, a top-drive controller, an estimator of the bit's motion, a
stepper. Each lives in one module and declares, in one class:

* its parameters (:class:`Param`: name, unit, allowed range, default), validated at the
  boundary by :meth:`Part.check`;
* its states (``n_states``), the signals it reads (``inputs``) and the ones it produces
  (``outputs``), by name: the loop is wired by these names (``stickslip.engine.system``);
* a **record**: a ``typing.NamedTuple`` class holding the part's numbers for one case (the
  engine builds one row per case) and, as methods, its compiled code. The engine calls
  those methods through the interface functions of its role (``torque``, ``rates``, ...,
  declared with :func:`interface`); numba compiles the method of the record's class, so a
  kernel holds exactly the parts of the run it serves.

The records' methods run compiled on one case at a time, with numba's reference counting
off (:data:`HOT`): they read and write the arrays they are given and allocate nothing.
"""
from __future__ import annotations

import functools
import inspect
import math
from dataclasses import dataclass, fields, is_dataclass
from typing import ClassVar, NamedTuple

import numpy as np
from numba.core import cgutils, types
from numba.extending import intrinsic, overload

from .. import validation as v

#: numba options of the code that runs every step: no reference counting of the arrays it
#: is handed (a call with k array arguments otherwise costs 2k atomic operations, about
#: half the lumped string's step, and keeps LLVM from inlining it; docs/choices.md), no
#: Python wrapper (never called from Python)
HOT = {"_nrt": False, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}


def interface(stub=None, *, hot=True):
    """Declare a compiled interface function of a role: ``stub(self, ...)`` called in
    compiled code with ``self`` a part's record runs ``type(self).<stub's name>``, which
    must take the same arguments (names included). A record without that method may
    inherit a default: the stub's ``default`` attribute, set with :func:`default`.
    ``hot=False`` for set-up code that allocates (compiled with reference counting)."""
    if stub is None:
        return lambda s: interface(s, hot=hot)
    name = stub.__name__

    def impl_of(cls):
        impl = getattr(cls, name, None) if cls is not None else None
        return impl if impl is not None else getattr(dispatch, "default", None)

    @functools.wraps(stub)
    def dispatch(*args):  # the same choice in Python (records run interpreted too)
        return impl_of(type(args[0]))(*args)

    def typer(*args):
        return impl_of(getattr(args[0], "instance_class", None))

    typer.__signature__ = inspect.signature(stub)
    overload(dispatch, jit_options=HOT if hot else {})(typer)
    return dispatch


def flag(stub):
    """Declare a compiled constant of a role: ``stub(self)`` in compiled code is the
    boolean class attribute of the same name of the part whose record ``self`` is (a
    constant of the record's type, so the compiler folds the branches it guards)."""
    name = stub.__name__

    @functools.wraps(stub)
    def dispatch(self):
        return bool(getattr(type(self).part, name))

    def typer(self):
        part = getattr(getattr(self, "instance_class", None), "part", None)
        if part is None:
            return None
        return _TRUE if getattr(part, name) else _FALSE

    overload(dispatch, jit_options=HOT)(typer)
    return dispatch


def _TRUE(self):
    return True


def _FALSE(self):
    return False


def default(stub):
    """Decorator: the default implementation of the interface function ``stub``."""
    def attach(fn):
        stub.default = fn
        return fn
    return attach


class Shared(NamedTuple):
    """A field of a batch record that all its cases share (not one row per case): a
    case's record gets ``value`` itself. For large arrays that are the same in every case
    (an observer's matrices)."""

    value: np.ndarray


def _row_type(ty):
    """The numba type of one case of the batch record type ``ty``: each 1-d array field a
    scalar, each 2-d one a row (a C-contiguous 1-d array), each Shared field its value,
    each nested record its own row type."""
    fields = []
    for sub in ty.types:
        inner = getattr(sub, "instance_class", None)
        if inner is Shared:
            fields.append(sub.types[0])
        elif inner is not None:
            fields.append(_row_type(sub))
        elif sub.ndim == 1:
            fields.append(sub.dtype)
        else:
            fields.append(types.Array(sub.dtype, sub.ndim - 1, "C"))
    cls = ty.instance_class
    if all(f == fields[0] for f in fields):
        return types.NamedUniTuple(fields[0], len(fields), cls)
    return types.NamedTuple(fields, cls)


def _row_value(context, builder, ty, value, i):
    """Case ``i`` of the batch record ``value`` of type ``ty`` (see :func:`_row_type`)."""
    out = []
    for k, sub in enumerate(ty.types):
        v = builder.extract_value(value, k)
        inner = getattr(sub, "instance_class", None)
        if inner is Shared:
            out.append(builder.extract_value(v, 0))
        elif inner is not None:
            out.append(_row_value(context, builder, sub, v, i))
        else:
            out.append(_row_of(context, builder, sub, v, i))
    return context.make_tuple(builder, _row_type(ty), out)


def _row_of(context, builder, aryty, value, i):
    """Row ``i`` of an array: an element of a 1-d array, a view of a row of a 2-d one
    (sharing its memory; the caller keeps the batch alive)."""
    ary = context.make_array(aryty)(context, builder, value)
    ptr = cgutils.get_item_pointer2(context, builder, ary.data, cgutils.unpack_tuple(
        builder, ary.shape), cgutils.unpack_tuple(builder, ary.strides), aryty.layout,
        [i] + [context.get_constant(types.intp, 0)] * (aryty.ndim - 1))
    if aryty.ndim == 1:
        return builder.load(ptr)
    rowty = types.Array(aryty.dtype, aryty.ndim - 1, "C")
    row = context.make_array(rowty)(context, builder)
    shape = cgutils.unpack_tuple(builder, ary.shape)[1:]
    strides = cgutils.unpack_tuple(builder, ary.strides)[1:]
    context.populate_array(row, data=ptr, shape=shape, strides=strides,
                           itemsize=ary.itemsize, meminfo=ary.meminfo)
    if context.enable_nrt:  # a new reference, as the caller will release it
        context.nrt.incref(builder, rowty, row._getvalue())
    return row._getvalue()


@intrinsic
def take(typingctx, batch, i):
    """Case ``i`` of a batch record (compiled code): the record whose fields are the
    batch's fields at row ``i`` (a scalar of a 1-d field, a row of a 2-d one), recursively
    for fields that are records themselves. (An intrinsic: the record's construction
    costs no compilation of its own, where a constructor per record type took ~0.8 s for
    a whole loop.)"""
    if getattr(batch, "instance_class", None) is None or not isinstance(i, types.Integer):
        return None

    def codegen(context, builder, sig, args):
        idx = context.cast(builder, args[1], sig.args[1], types.intp)
        return _row_value(context, builder, sig.args[0], args[0], idx)
    return _row_type(batch)(batch, i), codegen


@intrinsic
def ref(typingctx, value):
    """A pointer to a copy of ``value`` (a record, a tuple of arrays) in the calling
    function's frame, valid while it runs. The engine's hot calls pass a loop's records
    and work arrays this way: numba passes every field of a tuple as its own argument, and
    a call taking a whole loop passed ~200 of them (measured: the N-node chain's implicit
    step 2.9 -> 2.3 µs, docs/choices.md)."""
    def codegen(context, builder, sig, args):
        return cgutils.alloca_once_value(builder, args[0])
    return types.CPointer(value)(value), codegen


@intrinsic
def deref(typingctx, ptr):
    """The value a :func:`ref` pointer points to."""
    if not isinstance(ptr, types.CPointer):
        return None

    def codegen(context, builder, sig, args):
        return builder.load(args[0])
    return ptr.dtype(ptr), codegen


# --- parameters ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Param:
    """A part's parameter: ``name``, ``unit`` (SI, as the config writes it), the allowed
    range ``[low, high]`` (``low_open``: ``low`` itself excluded), its ``default``."""

    name: str
    unit: str
    default: float
    description: str = ""
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False

    def check(self, label: str, value) -> float:
        """``value`` as a float in the allowed range, else InputError naming ``label``."""
        if self.low == 0.0 and self.high == math.inf:
            return v.positive(label, value, unit=self.unit, allow_zero=not self.low_open)
        x = v.number(label, value, unit=self.unit)
        if self.low_open and not x > self.low:
            u = f" {self.unit}" if self.unit else ""
            raise v.InputError(f"{label} must be > {self.low:g}{u}, got {x:g}")
        return v.in_range(label, x, self.low, self.high, unit=self.unit)

    def help(self) -> str:
        return f"{self.name} [{self.unit}]" if self.unit else self.name


def positive(name, unit, default, description=""):
    """A parameter that must be > 0."""
    return Param(name, unit, default, description, low=0.0, low_open=True)


def nonnegative(name, unit, default, description=""):
    """A :class:`Param` allowed from 0 up."""
    return Param(name, unit, default, description, low=0.0)


@dataclass(frozen=True)
class Gain:
    """A controller's number as the tuner and the checks see it: a free gain, or an
    option of a tuning rule.

    ``bounds`` (lo, hi): the range the tuner searches unless given others; ``ceiling``: the
    physical limit, the most a user may raise a bound to (and what a law accepts);
    ``minimum``: the least value allowed (0 for a gain; a time constant may need > 0);
    ``initial``: the tuner's initial guess (docs/model.md §8)."""

    name: str
    unit: str
    bounds: tuple[float, float]
    ceiling: float
    description: str = ""
    minimum: float = 0.0
    initial: float = 0.0

    def __post_init__(self):
        lo, hi = (float(x) for x in self.bounds)
        if not self.minimum <= lo <= hi <= self.ceiling:
            raise ValueError(f"parameter {self.name}: needs minimum <= lo <= hi <= ceiling")
        if not lo <= self.initial <= hi:
            raise ValueError(f"parameter {self.name}: initial guess outside its bounds")
        object.__setattr__(self, "bounds", (lo, hi))

    def check(self, label: str, value, lo: float | None = None, hi: float | None = None) -> float:
        """``value`` as a float in [lo, hi] (default: [minimum, ceiling]); else InputError
        naming ``label`` and the unit."""
        lo = self.minimum if lo is None else lo
        hi = self.ceiling if hi is None else hi
        return v.in_range(label, value, lo, hi, unit=self.unit)

    def check_pair(self, pair) -> tuple[float, float]:
        """User tuning bounds (lo, hi) of this parameter, validated:
        ``minimum <= lo <= hi <= ceiling``."""
        try:
            lo, hi = pair
        except (TypeError, ValueError):
            raise v.InputError(f"bounds: {self.name} must be a pair (lo, hi) "
                               f"[{self.unit}]") from None
        lo = self.check(f"bounds: {self.name} low", lo)
        hi = self.check(f"bounds: {self.name} high", hi)
        if lo > hi:
            raise v.InputError(f"bounds: {self.name} low ({lo:g}) must be <= high ({hi:g}) "
                               f"{self.unit}")
        return lo, hi

    def help(self) -> str:
        """``kP [N·m/rad]`` for help texts."""
        return f"{self.name} [{self.unit}]"


class Part:
    """Base of the parts: the declarations the engine and the front ends read.

    ``role``: which place in the loop the part takes (``string``, ``bit``, ``wob``,
    ``top``, ``estimator``, ``stepper``); ``name``: its registry key (a config's or the
    CLI's choice); ``params``: its :class:`Param` declarations (a dataclass part has one
    field per declared parameter, checked by :meth:`check` with ``label_prefix``);
    ``inputs``/``outputs``: the signals it reads and produces (``stickslip.engine.system``);
    ``Record``: its compiled record class."""

    role: ClassVar[str] = ""
    name: ClassVar[str] = ""
    params: ClassVar[tuple] = ()
    inputs: ClassVar[tuple] = ()
    outputs: ClassVar[tuple] = ()
    label_prefix: ClassVar[str] = ""
    Record: ClassVar[type]

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "Record" in cls.__dict__:
            cls.Record.part = cls  # the record knows its part (compiled flags read it)

    def check(self):
        """Validate the declared parameters (frozen dataclasses: call from __post_init__)."""
        for p in self.params:
            value = p.check(self.label_prefix + p.name, getattr(self, p.name))
            object.__setattr__(self, p.name, value)

    def n_states(self, string_nodes: int) -> int:
        """States of this part in a loop whose string has ``string_nodes`` nodes."""
        return 0

    def values(self, cases: int, **context) -> dict:
        """The record's field values for ``cases`` cases (scalars broadcast; arrays with
        one row per case)."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        if not is_dataclass(self):
            return {"name": self.name}
        return {f.name: getattr(self, f.name) for f in fields(self)}


def batch_record(cls, cases: int, values: dict):
    """A record of ``cls`` for ``cases`` cases: every field an array with one row per case.
    ``values`` maps each field to a scalar (the same for every case), a (cases,) array or
    a (cases, k) array (a vector per case: the part broadcasts shared vectors itself), or
    to a record already built (a nested one)."""
    out = {}
    for name in cls._fields:
        x = values[name]
        if isinstance(x, tuple) and hasattr(x, "_fields"):  # nested or Shared
            out[name] = x
            continue
        a = np.asarray(x)
        dtype = np.int64 if a.dtype.kind in "biu" else np.float64
        if a.ndim == 0:
            a = np.broadcast_to(a, (cases,))
        elif a.shape[0] != cases:
            raise ValueError(f"{cls.__qualname__}.{name}: {a.shape[0]} rows for {cases} cases")
        a = np.ascontiguousarray(a, dtype=dtype)
        out[name] = a if a.flags.writeable else a.copy()  # one array type for every batch
    return cls(**out)
