"""set_iteration_order against real sets on the running interpreter."""

import numba
import numpy as np
import pytest

from algt.metrics._pyset import set_iteration_order


def _check(keys, rng):
    """Add the distinct ``keys`` in a random order; the emulation must list them as ``set`` does."""
    index = {k: i for i, k in enumerate(keys)}
    assert len(index) == len(keys)
    order = rng.permutation(len(keys)).astype(np.int64)
    in_order = [keys[i] for i in order]
    expected = [index[k] for k in set(in_order)]
    hashes = np.array([hash(k) for k in keys], dtype=np.int64)
    got = set_iteration_order(hashes, order)
    assert got.dtype == np.int64
    assert got.tolist() == expected


def _distinct_tuples(xy):
    return list(dict.fromkeys(map(tuple, xy.tolist())))


def _lattice(rng, n):
    return _distinct_tuples(np.round(rng.uniform(0, 4000, (n, 2)), 1))


def _interpolated(rng, n):
    """Points along random segments, as a resampled polyline gives them (unrounded floats)."""
    a, b = rng.uniform(0, 4000, (2, n, 2))
    t = rng.integers(0, 7, (n, 1)) / 7
    return _distinct_tuples(a + (b - a) * t)


def _integer_valued(rng, n):
    """Integer-valued floats hash to small ints, so their tuples collide in patterns."""
    side = max(2, int(np.sqrt(n)) + 1)
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2).astype(float)
    return _distinct_tuples(grid[rng.permutation(len(grid))[:n]])


@pytest.mark.parametrize("make", [_lattice, _interpolated, _integer_valued])
@pytest.mark.parametrize("n", [0, 1, 5, 7, 8, 50, 300, 1000, 5000])
def test_order_of_float_tuple_sets_matches_python(make, n):
    rng = np.random.default_rng(n * 7 + len(make.__name__))
    for _ in range(20 if n <= 300 else 3):
        _check(make(rng, n), rng)


def test_order_of_mixed_and_negative_coordinates_matches_python():
    rng = np.random.default_rng(11)
    for _ in range(30):
        n = int(rng.integers(0, 700))
        xy = np.round(rng.uniform(-50, 50, (n, 2)), int(rng.integers(0, 3)))
        _check(_distinct_tuples(xy), rng)


@pytest.mark.parametrize("step", [1, 8, 1024, 2**20, 2**40, 2**61 - 1])
def test_order_of_int_sets_with_colliding_low_bits_matches_python(step):
    """Keys sharing their low bits pile onto one slot: linear probes, perturbation, resizes."""
    rng = np.random.default_rng(step % 1000)
    for n in [3, 5, 6, 19, 20, 77, 78, 400, 3000]:
        _check([step * k for k in range(-n // 3, n - n // 3)], rng)


def test_order_with_equal_hashes_of_distinct_keys_matches_python():
    # hash(-1) == hash(-2) == -2, and ints hash modulo 2**61 - 1
    m = 2**61 - 1
    keys = [-1, -2, 0, m, 2 * m, -m, 1, m + 1, 2**64, -(2**64)] + [k * m for k in range(3, 40)]
    rng = np.random.default_rng(5)
    for _ in range(20):
        _check(keys, rng)


def test_order_past_the_50000_resize_rule_matches_python():
    # the table resizes at 78643 keys with used > 50000, so to used * 2
    rng = np.random.default_rng(6)
    _check(_lattice(rng, 100_000), rng)
    _check([1024 * k for k in range(100_000)], rng)


def test_set_of_list_and_add_loop_give_the_same_order():
    """What the emulation models: ``set(a_list)`` adds the elements one by one."""
    rng = np.random.default_rng(7)
    keys = _lattice(rng, 500) + [8 * k for k in range(200)]
    s = set()
    for k in keys:
        s.add(k)
    assert list(s) == list(set(keys))


def test_callable_from_numba_code():
    @numba.njit
    def first_of_set(hashes, order):
        return set_iteration_order(hashes, order)[0]

    keys = [(0.5, 1.5), (2.0, 3.0), (8.0, 0.0)]
    hashes = np.array([hash(k) for k in keys], dtype=np.int64)
    assert first_of_set(hashes, np.arange(3, dtype=np.int64)) == keys.index(next(iter(set(keys))))
