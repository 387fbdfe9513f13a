"""The speed changes of the image module give the results of the direct computations they replace:
boxed blur + sampling (sampling.sample_blurred) bit for bit, the compiled rim path search
(rim.best_path) path for path, the FFT radial smoothing (rim.smooth_radial) to rounding."""

import cv2
import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view
from scipy.ndimage import gaussian_filter1d

from shellinfer.image.rim import best_path, smooth_radial
from shellinfer.image.sampling import sample_blurred


@pytest.mark.parametrize("shape", [(1224, 1632), (301, 417)])
def test_boxed_blur_sampling_equals_whole_frame(shape):
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur((rng.random(shape) * 255).astype(np.float32), (0, 0), 2.0)
    H, W = shape
    for _ in range(60):
        sigma = float(rng.uniform(0.31, 3.0))
        cx, cy = rng.uniform(-0.1 * W, 1.1 * W), rng.uniform(-0.1 * H, 1.1 * H)
        r = rng.uniform(5, 0.5 * max(H, W))
        phi = np.linspace(0, 2 * np.pi, 180, endpoint=False)
        rr = np.linspace(0.3 * r, 1.2 * r, 40)
        xs = (cx + np.cos(phi)[:, None] * rr).astype(np.float32)
        ys = (cy - np.sin(phi)[:, None] * rr).astype(np.float32)
        ref = cv2.remap(cv2.GaussianBlur(img, (0, 0), sigma), xs, ys, cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        assert np.array_equal(ref, sample_blurred(img, xs, ys, sigma), equal_nan=True)


def _reference_path(Z, kmax, penalty=0.3):
    """The former vectorised recursion of best_path (one map)."""
    n, m = Z.shape
    q = n // 4
    order = np.concatenate([np.arange(n - q, n), np.arange(n), np.arange(q)])
    shifts = np.arange(-kmax, kmax + 1)
    cost = penalty * np.abs(shifts)
    back = np.zeros((len(order), m), int)
    Sp = np.full(m + 2 * kmax, -np.inf)
    Sp[kmax:kmax + m] = Z[order[0]]
    win = sliding_window_view(Sp, 2 * kmax + 1)
    for t in range(1, len(order)):
        cand = win - cost
        j = np.argmax(cand, axis=1)
        back[t] = shifts[j]
        Sp[kmax:kmax + m] = cand[np.arange(m), j] + Z[order[t]]
    path = np.empty(len(order), int)
    path[-1] = np.argmax(Sp[kmax:kmax + m])
    for t in range(len(order) - 1, 0, -1):
        path[t - 1] = path[t] + back[t, path[t]]
    return path[q:q + n]


def test_compiled_path_search_equals_reference():
    rng = np.random.default_rng(5)
    for trial in range(12):
        n, m, k = int(rng.choice([64, 720])), int(rng.integers(12, 180)), int(rng.integers(1, 8))
        Z = rng.normal(size=(3, n, m))
        if trial % 2:
            Z = np.round(Z, 1)  # ties: the first best shift, as the reference
        paths, scores = best_path(Z, k)
        for b in range(3):
            ref = _reference_path(Z[b], k)
            assert np.array_equal(paths[b], ref)
            assert scores[b] == np.mean(Z[b][np.arange(n), ref])


def test_fft_radial_smoothing_equals_direct():
    rng = np.random.default_rng(7)
    A = np.cumsum(rng.normal(size=(90, 183)), axis=1)
    for sigma, truncate, order in ((8.0, 4.0, 0), (12.0, 4.0, 0), (20.4, 2.0, 0), (51.2, 2.0, 0), (3.0, 4.0, 0),
                                   (12.8, 3.0, 2), (14.0, 3.0, 2), (3.0, 3.0, 2)):
        ref = gaussian_filter1d(A, sigma, axis=1, order=order, mode="nearest", truncate=truncate)
        got = smooth_radial(A, sigma, truncate, order)
        assert np.max(np.abs(got - ref)) <= 1e-12 * np.max(np.abs(ref))
