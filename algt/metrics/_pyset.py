"""Iteration order of a CPython ``set``, emulated from the keys' hashes alone.

The reference evaluator collects matched points in a ``set`` of ``(x, y)`` float
tuples and returns ``list(visited)``; the pairing that follows is done in that
order, so reproducing its scores exactly means reproducing the order in which
CPython iterates that set.  The order depends only on the hashes of the keys and
on the order they were added, so it can be computed without building the tuples.

:func:`set_iteration_order` replays, on a table of key indices, what CPython's
``Objects/setobject.c`` does for ``s = set(); for k in keys: s.add(k)`` (which is
also what ``set(a_list)`` does: a list is added element by element; a set or
dict argument would take other paths):

* the table starts with ``PySet_MINSIZE`` = 8 slots;
* a new key goes to the first empty slot on its probe path: slot ``i = hash &
  mask``, then, only when ``i + LINEAR_PROBES <= mask`` (no wrap-around), the 9
  slots after it; then ``perturb >>= PERTURB_SHIFT`` (5, ``perturb`` an unsigned
  copy of the hash) and ``i = (i*5 + 1 + perturb) & mask``, and so on;
* after each new key, if ``fill*5 >= mask*3`` the table is resized to the
  smallest power of two greater than ``used*4`` (``used*2`` when ``used > 50000``),
  the old table's entries being re-inserted in old-slot order along the same
  probe path (``set_insert_clean``);
* iteration walks the table from slot 0 up.

With distinct keys and no deletions, ``fill == used`` always and every insertion
simply takes the first empty slot on the path, so equality tests and dummy
entries never come into play.  Hashes are ``Py_hash_t`` values (``hash(key)``,
which fits int64 and is never -1).

Checked against real sets on CPython 3.11 (3.11.7); tests/metrics/test_pyset.py
runs the comparison on whatever interpreter runs the tests, so a version whose set
code differs shows up there.  Other versions were not checked.  (The hashes passed
in are the caller's business: tuple and float hashing are version-dependent too,
e.g. tuple hashing changed in 3.8.)
"""

import numba
import numpy as np

_MINSIZE = 8  # PySet_MINSIZE


@numba.njit(cache=True)
def _first_empty_slot(table, mask, h):
    """The slot ``set_add_entry``/``set_insert_clean`` fill for a new key of hash ``h``."""
    lp = np.uint64(9)  # LINEAR_PROBES
    shift = np.uint64(5)  # PERTURB_SHIFT
    one = np.uint64(1)
    five = np.uint64(5)
    perturb = np.uint64(h)  # Py_hash_t -> size_t: the same 64 bits, unsigned
    i = perturb & mask
    while True:
        if table[i] < 0:
            return i
        if i + lp <= mask:
            j = i + one
            end = i + lp
            while j <= end:
                if table[j] < 0:
                    return j
                j += one
        perturb >>= shift
        i = (i * five + one + perturb) & mask


@numba.njit(cache=True)
def _add_keys(table, hashes, keys, start, stop):
    """Add ``keys[start:stop]`` to ``table`` (no resize check)."""
    mask = np.uint64(table.shape[0] - 1)
    for t in range(start, stop):
        k = keys[t]
        table[_first_empty_slot(table, mask, hashes[k])] = k


@numba.njit(cache=True)
def _grown(table, hashes, newsize):
    """``set_table_resize``: a new table with the old one's keys, re-inserted in old-slot order."""
    newtable = np.full(newsize, -1, np.int64)
    newmask = np.uint64(newsize - 1)
    for s in range(table.shape[0]):
        k = table[s]
        if k >= 0:
            newtable[_first_empty_slot(newtable, newmask, hashes[k])] = k
    return newtable


@numba.njit(cache=True)
def set_iteration_order(hashes, order):
    """The keys ``order`` (indices into ``hashes``), in the order ``list(the_set)`` gives them.

    ``hashes[k]`` is ``hash(key k)`` (int64); ``order`` lists distinct key indices in
    the order they are added to an initially empty set.  Returns an int64 array of
    the same indices, in CPython's iteration order.
    """
    n = order.shape[0]
    table = np.full(_MINSIZE, -1, np.int64)  # slot -> key index, -1 for empty
    used = 0
    # With no deletions fill == used, and CPython resizes right after the insertion
    # that makes fill*5 >= mask*3, i.e. once used reaches ceil(3*mask/5) -- even when
    # that insertion is the last one.  The adds between resizes run in _add_keys:
    # reassigning ``table`` inside the per-key loop would cost numba a refcount
    # round trip per key (about 3x slower at 640 keys).
    while True:
        need = (3 * (table.shape[0] - 1) + 4) // 5
        stop = min(n, need)
        _add_keys(table, hashes, order, used, stop)
        used = stop
        if used < need:
            break
        minused = used * 2 if used > 50000 else used * 4
        newsize = _MINSIZE
        while newsize <= minused:  # smallest power of two > minused
            newsize <<= 1
        table = _grown(table, hashes, newsize)
    out = np.empty(n, np.int64)
    c = 0
    for s in range(table.shape[0]):  # iteration: slot 0 upwards
        if table[s] >= 0:
            out[c] = table[s]
            c += 1
    return out
