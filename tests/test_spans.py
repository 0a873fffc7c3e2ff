"""stickslip.core.spans: views without reference counting, as the kernel uses them.

The kernel's results with spans are checked by every engine test (against scipy, closed
forms, the frozen study numbers); here the views themselves: they read and write the
parent's memory, of floats and of integers, and they are registered with numba as views of
their array. Without that registration numba's dead-code elimination, after inlining the
right-hand side into the kernel, dropped the bit node's stores made through a span (a
100-node RK4 run then diverged in its first step); the small functions here do not trigger
that elimination, so the registration is checked directly. The bit-pattern views
(``bit_span``) carry the kernel's vectorised maxima: the implicit step's error estimate and
the long state's divergence test, checked here against their float definitions on states
with NaN, ±inf and values at the 1e9 bound."""
import numpy as np
from numba import njit
from numba.core import ir_utils

import pytest

from stickslip.core import engine as E
from stickslip.core import integrators as I
from stickslip.core.spans import bit_span, from_bits, span, tail


@njit
def _window(a, start, length):
    v = span(a, start, length)
    w = tail(a, start + length)
    return v.copy(), w.copy(), v.size, w.size


@njit(inline="always")
def _write_upper_half(a, n):
    v = span(a, n, n)
    for i in range(n):
        v[i] = 10.0 * i + 1.0


@njit
def _writes_then_reads(n):
    a = np.zeros(2 * n)
    _write_upper_half(a, n)
    a[2 * n - 1] *= 2.0  # reads a store made through the span
    return a


@njit
def _write_through(a, start, x):
    span(a, start, 1)[0] = x


def test_a_span_is_the_slice_it_names():
    a = np.arange(10.0)
    v, w, nv, nw = _window(a, 3, 4)
    np.testing.assert_array_equal(v, a[3:7])
    np.testing.assert_array_equal(w, a[7:])
    assert (nv, nw) == (4, 3)


def test_a_span_of_integers():
    a = np.arange(6, dtype=np.int64)
    v, w, _, _ = _window(a, 1, 2)
    np.testing.assert_array_equal(v, [1, 2])
    np.testing.assert_array_equal(w, [3, 4, 5])


def test_stores_through_a_span_reach_the_array():
    a = np.zeros(5)
    _write_through(a, 3, 7.5)
    np.testing.assert_array_equal(a, [0, 0, 0, 7.5, 0])
    np.testing.assert_array_equal(_writes_then_reads(3), [0, 0, 0, 1, 11, 42])


def test_spans_are_registered_as_views_of_their_array():
    for name in ("span", "tail", "bit_span"):
        assert (name, "stickslip.core.spans") in ir_utils.alias_func_extensions


@njit
def _bits_back(a, i):
    return from_bits(bit_span(a, 0, a.size)[i])


def test_bit_span_reads_the_doubles_bits():
    a = np.array([1.5, -0.0, np.inf, np.nan, 1e-310])
    np.testing.assert_array_equal(_bit_view(a), a.view(np.int64))
    for i in range(a.size):
        assert np.array_equal(np.float64(_bits_back(a, i)), a[i], equal_nan=True)


@njit
def _bit_view(a):
    return bit_span(a, 0, a.size).copy()


def _states(n, rng):
    """Random chain states (angles, speeds, 3 controller states) with one bad entry."""
    for bad in (None, np.nan, np.inf, -np.inf, 1e9, -1e9, np.nextafter(1e9, 2e9), 5e300):
        for where in ("angle", "speed", "ctrl"):
            z = rng.standard_normal(2 * n + 3) * 10.0
            if bad is not None:
                z[{"angle": 2, "speed": n + 1, "ctrl": 2 * n + 1}[where]] = bad
            yield z


@njit
def _finite_long(y, n):
    return E._chain_finite_long(y, n)


@njit
def _finite(y, n):
    return E._chain_finite(y, n)


def test_long_divergence_test_equals_the_float_one():
    """_chain_finite_long (bit maxima) against _chain_finite (float comparisons) and their
    definition: all entries finite and every node speed within 1e9."""
    rng = np.random.default_rng(11)
    n = 7
    for z in _states(n, rng):
        want = bool(np.all(np.isfinite(z)) and np.all(np.abs(z[n:2 * n]) <= 1e9))
        assert _finite_long(z, n) == want == _finite(z, n), z


@pytest.mark.parametrize("n", [2, 5, 101])
def test_error_estimate_equals_the_float_maximum(n):
    """The implicit step's error estimate (bit maxima) against max(|U_w|, wn |U_φ|) /
    (LOCAL_TOL w_ref) in floats, NaN left out (as numba's max leaves it out)."""
    rng = np.random.default_rng(n)
    fp = np.zeros(E.NF)
    fp[E.F_WREF], fp[E.F_WN] = 2 * np.pi, 0.81
    for z in _states(n, rng):
        u = z[:2 * n]
        a = np.abs(u)
        sc = 1.0 / (I.LOCAL_TOL * fp[E.F_WREF])  # the estimate's own scaling, as written
        w = np.max(np.where(np.isnan(a[n:]), 0.0, a[n:])) * sc
        p = np.max(np.where(np.isnan(a[:n]), 0.0, a[:n])) * fp[E.F_WN] * sc
        assert _error(fp, n, u.copy()) == max(w, p)


@njit
def _error(fp, n, u):
    return I._error(fp, n, u)
