"""The batched rim path search (rim.best_path on a stack) gives the same paths and scores as the
one-map recursion it replaced (kept here as the reference), map by map."""

import numpy as np

from shellinfer.image.rim import best_path


def _reference(Z, kmax, penalty=0.3):
    # The pre-batching implementation: shifted copies stacked per step.
    n, m = Z.shape
    q = n // 4
    order = np.concatenate([np.arange(n - q, n), np.arange(n), np.arange(q)])
    shifts = np.arange(-kmax, kmax + 1)
    cost = penalty * np.abs(shifts)
    S = Z[order[0]].copy()
    back = np.empty((len(order), m), np.int16)
    back[0] = 0
    pad = np.full(kmax, -np.inf)
    for t in range(1, len(order)):
        Sp = np.concatenate([pad, S, pad])
        cand = np.stack([Sp[kmax + d: kmax + d + m] for d in shifts]) - cost[:, None]
        j = np.argmax(cand, axis=0)
        back[t] = shifts[j]
        S = cand[j, np.arange(m)] + Z[order[t]]
    path = np.empty(len(order), int)
    path[-1] = int(np.argmax(S))
    for t in range(len(order) - 1, 0, -1):
        path[t - 1] = path[t] + back[t, path[t]]
    mid = path[q:q + n]
    return mid, float(np.mean(Z[np.arange(n), mid]))


def test_batched_path_equals_reference():
    rng = np.random.default_rng(11)
    n, m = 120, 40
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    # A wavy ridge in noise, its scrambled copies, and an integer-valued map (ties in the argmax).
    ridge = np.zeros((n, m))
    ridge[np.arange(n), (20 + 6 * np.sin(3 * phi)).astype(int)] = 4.0
    maps = [ridge + rng.normal(size=(n, m)), rng.normal(size=(n, m)), rng.normal(size=(n, m)),
            rng.integers(0, 3, size=(n, m)).astype(float)]
    for kmax in (1, 3):
        paths, scores = best_path(np.stack(maps), kmax)
        for Z, p, s in zip(maps, paths, scores):
            ref_p, ref_s = _reference(Z, kmax)
            np.testing.assert_array_equal(p, ref_p)
            assert s == ref_s
            one_p, one_s = best_path(Z, kmax)
            np.testing.assert_array_equal(one_p, ref_p)
            assert one_s == ref_s
    # The ridge is found (the test can fail if the recursion breaks).
    p, _ = best_path(maps[0], 3)
    assert np.mean(np.abs(p - (20 + 6 * np.sin(3 * phi)).astype(int)) <= 1) > 0.9
