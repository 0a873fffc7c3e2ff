"""stickslip.core.spans: views without reference counting, as the kernel uses them.

The kernel's results with spans are checked by every engine test (against scipy, closed
forms, the frozen study numbers); here the views themselves: they read and write the
parent's memory, of floats and of integers, and they are registered with numba as views of
their array. Without that registration numba's dead-code elimination, after inlining the
right-hand side into the kernel, dropped the bit node's stores made through a span (a
100-node RK4 run then diverged in its first step); the small functions here do not trigger
that elimination, so the registration is checked directly."""
import numpy as np
from numba import njit
from numba.core import ir_utils

from stickslip.core.spans import span, tail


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
    for name in ("span", "tail"):
        assert (name, "stickslip.core.spans") in ir_utils.alias_func_extensions
