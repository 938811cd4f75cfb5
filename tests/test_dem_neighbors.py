"""Linked-cell Verlet list against an independent numpy brute force; history transfer."""

import itertools

import numpy as np
import pytest

from dem.neighbors import NeighborList


def numpy_pairs(x, r, skin, lo, hi, periodic):
    """Independent reference: all periodic images within one box length, plain numpy."""
    L = np.asarray(hi) - np.asarray(lo)
    shifts = [np.array(s) * L for s in itertools.product(*[(-1, 0, 1) if p else (0,) for p in periodic])]
    out = set()
    n = len(x)
    for i in range(n):
        for s in shifts:
            d = np.linalg.norm(x[i] - (x + s), axis=1)
            for j in np.nonzero(d < r[i] + r + skin)[0]:
                if j > i:
                    out.add((i, int(j)))
    return out


@pytest.mark.parametrize("periodic", [(False, False, False), (True, True, False), (True, True, True)])
def test_cell_list_pairs_equal_brute_force_polydisperse(periodic):
    rng = np.random.default_rng(1)
    n = 400
    lo, hi = np.zeros(3), np.array([0.05, 0.04, 0.06])
    x = lo + rng.random((n, 3)) * (hi - lo)
    r = rng.uniform(0.0008, 0.0025, n)
    skin = 0.0007
    nl = NeighborList(skin, lo, hi, periodic)
    nl.build(x, r)
    got = {tuple(p) for p in nl.pairs().tolist()}
    ref = numpy_pairs(x, r, skin, lo, hi, periodic)
    assert len(ref) > 100
    assert got == ref


def test_history_survives_rebuild_and_removal():
    rng = np.random.default_rng(2)
    n = 200
    lo, hi = np.zeros(3), np.full(3, 0.03)
    x = rng.random((n, 3)) * 0.03
    r = np.full(n, 0.001)
    nl = NeighborList(0.001, lo, hi, (False,) * 3)
    nl.build(x, r)
    pairs = nl.pairs()
    # tag every entry's history with its pair (as a touching contact)
    nl.hist[: nl.n_pairs, 0] = pairs[:, 0] * 1000 + pairs[:, 1]
    nl.touch[: nl.n_pairs] = 1
    x2 = x + rng.normal(scale=2e-4, size=x.shape)
    keep = np.ones(n, bool)
    keep[::7] = False
    old_to_new = np.full(n, -1)
    old_to_new[keep] = np.arange(keep.sum())
    nl.build(x2[keep], r[keep], old_to_new=old_to_new)
    new_to_old = np.nonzero(keep)[0]
    survivors = {(int(a), int(b)) for a, b in pairs.tolist()}
    checked = 0
    for k, (i, j) in enumerate(nl.pairs().tolist()):
        oi, oj = new_to_old[i], new_to_old[j]
        tag = nl.hist[k, 0]
        if (oi, oj) in survivors:
            assert tag == oi * 1000 + oj
            checked += 1
        else:
            assert tag == 0.0
    assert checked > 20


def test_history_follows_a_permutation_with_antisymmetric_sign():
    """Reordering particles flips the orientation of some pairs: their history (a relative
    displacement of i with respect to j) must change sign."""
    rng = np.random.default_rng(3)
    n = 150
    x = rng.random((n, 3)) * 0.025
    r = np.full(n, 0.001)
    nl = NeighborList(0.001, np.zeros(3), np.full(3, 0.025), (False,) * 3)
    nl.build(x, r)
    pairs = nl.pairs()
    nl.hist[: nl.n_pairs, :] = (pairs[:, 0] * 1000 + pairs[:, 1])[:, None]
    nl.touch[: nl.n_pairs] = 1
    perm = rng.permutation(n)  # new particle k is old particle perm[k]
    inv = np.empty(n, np.int64)
    inv[perm] = np.arange(n)
    nl.build(x[perm], r, old_to_new=inv)
    flipped = 0
    for k, (i, j) in enumerate(nl.pairs().tolist()):
        oi, oj = perm[i], perm[j]
        a, b = min(oi, oj), max(oi, oj)
        sign = 1 if oi < oj else -1
        flipped += sign < 0
        assert np.all(nl.hist[k] == sign * (a * 1000 + b)) and nl.touch[k] == 1
    assert flipped > 20


def test_periodic_box_too_small_is_rejected():
    nl = NeighborList(0.001, np.zeros(3), np.array([0.005, 1, 1]), (True, False, False))
    with pytest.raises(ValueError, match="periodic box length"):
        nl.build(np.array([[0.001, 0.5, 0.5]]), np.array([0.001]))


@pytest.mark.parametrize("shift", [0.0, 0.37])
def test_one_pass_serial_build_equals_the_two_pass_parallel_build(shift):
    """The single-thread build (count and fill in one pass, refilled on overflow) lists the same
    pairs in the same order as the count-then-fill build of several threads, and as brute force."""
    import numba

    from dem.neighbors import brute_force_pairs

    rng = np.random.default_rng(3)
    length = np.array([1.1, 0.9, 1.3])
    x = rng.uniform(0.0, 1.0, (300, 3)) * length
    r = rng.uniform(0.04, 0.06, 300)
    lists = {}
    before = numba.get_num_threads()
    try:
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            nl = NeighborList(0.02, [0, 0, 0], length, [True, True, True], shift=shift * length[0])
            nl.build(x, r)  # capacity 0: overflow, reallocated and filled again
            assert nl.n_overflows == 1
            nl.build(x + 0.001, r)  # fits: one pass at one thread
            lists[threads] = (nl.start.copy(), nl.j_index[:nl.n_pairs].copy(), nl.pairs())
    finally:
        numba.set_num_threads(before)
    ref = brute_force_pairs(x + 0.001, r, 0.02, nl.box, nl.periodic)
    for start, j, pairs in lists.values():
        assert np.array_equal(start, lists[1][0]) and np.array_equal(j, lists[1][1])
        assert {tuple(p) for p in pairs} == {tuple(p) for p in ref} and len(pairs) == len(ref)
