"""The tracker's fast paths agree with their plain definitions (issue 4: speed and confidence).

- :func:`quantize` (OpenCV lookups and saturating adds) against the binning
  rule written out per pixel;
- the kernel sums, which generate only the pixels inside each ellipse row by
  row, against a dense evaluation of the kernel over the whole image;
- :func:`region_histograms` (ellipses and discs in one pass) against the two
  separate functions;
- the bounded Levenberg-Marquardt solver against ``scipy.optimize.least_squares``;
- the two global confidence checks (pass disagreement, speed) on a segment
  result built by hand.
"""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import least_squares

import cv2

from solvers.tracking.features import (DEFAULT_BINS, HistogramBins, disc_histograms,
                                       ellipse_histograms, quantize, region_histograms)
from solvers.tracking.model import build_model
from solvers.tracking.occlusion import ConfidenceOptions, point_confidence
from solvers.tracking.segment import SegmentResult
from solvers.tracking.solve import levenberg_marquardt

M = DEFAULT_BINS.count


def _reference_bins(img, bins):
    """The binning rule of features.HistogramBins, pixel by pixel from OpenCV's HSV."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.int64)
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    chroma = bins.hue * bins.saturation * bins.value
    hi = (np.minimum(h, 179) * bins.hue) // 180
    si = np.clip((s - bins.min_saturation) * bins.saturation // (256 - bins.min_saturation),
                 0, bins.saturation - 1)
    vi = np.clip((v - bins.min_value) * bins.value // (256 - bins.min_value), 0, bins.value - 1)
    chromatic = (s >= bins.min_saturation) & (v >= bins.min_value)
    return np.where(chromatic, (hi * bins.saturation + si) * bins.value + vi,
                    chroma + (v * bins.gray) // 256)


@pytest.mark.parametrize("bins", [DEFAULT_BINS,
                                  HistogramBins(hue=12, saturation=4, value=4, gray=8,
                                                min_saturation=30, min_value=20)])
def test_quantize_matches_the_binning_rule_on_every_colour(bins):
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    img[0, :8] = [[0, 0, 0], [255, 255, 255], [0, 0, 255], [39, 39, 40], [40, 40, 40],
                  [0, 255, 255], [255, 0, 255], [128, 128, 128]]
    q = quantize([img, img[::-1].copy()], bins)
    np.testing.assert_array_equal(q[0], _reference_bins(img, bins))
    np.testing.assert_array_equal(q[1], _reference_bins(img[::-1].copy(), bins))


def _dense_histogram(Q, c, unit, stride):
    """Kernel histogram summing over every pixel of the image (no bounding box at all)."""
    H, W = Q.shape
    ys, xs = np.mgrid[0:H:stride, 0:W:stride]
    q = np.stack([xs + 0.5 - c[0], ys + 0.5 - c[1]], axis=-1)
    uv = q @ unit.T
    r2 = (uv ** 2).sum(axis=-1)
    k = np.where(r2 < 1.0, 1.0 - r2, 0.0)
    S = np.bincount(Q[ys, xs].reshape(-1), weights=k.reshape(-1), minlength=M)
    return S / S.sum() if S.sum() > 0 else None


def test_kernel_sums_take_exactly_the_pixels_inside_each_region():
    rng = np.random.default_rng(0)
    Q = rng.integers(0, M, (1, 90, 120)).astype(np.uint8)
    n = 40
    a = rng.uniform([-20, -20], [140, 110], (n, 2))
    b = a + rng.normal(0, 30, (n, 2))
    hh = rng.uniform(2, 12, n)
    stride = rng.integers(1, 4, n)
    p, _ = ellipse_histograms(Q, np.zeros(n, int), a, b, hh, M, 0.5, stride, jacobian=False)
    for i in range(n):
        e = b[i] - a[i]
        L = max(np.hypot(*e), 1.0)
        d = e / L
        unit = np.array([d / (0.5 * L), np.array([-d[1], d[0]]) / hh[i]])
        dense = _dense_histogram(Q[0], 0.5 * (a[i] + b[i]), unit, stride[i])
        if dense is not None:
            np.testing.assert_allclose(p[i], dense, atol=1e-12)
        else:                       # no pixel of the region in the image
            np.testing.assert_allclose(p[i], 1.0 / M)


def test_region_histograms_equal_the_separate_ellipse_and_disc_histograms():
    rng = np.random.default_rng(1)
    Q = rng.integers(0, M, (3, 80, 100)).astype(np.uint8)
    a = rng.uniform(10, 70, (5, 2))
    b = a + rng.normal(0, 15, (5, 2))
    c = rng.uniform(-5, 90, (4, 2))
    fe, fd = [0, 1, 2, 0, 1], [2, 1, 0, 2]
    hh, rad = rng.uniform(3, 8, 5), rng.uniform(4, 10, 4)
    se, sd = [1, 2, 1, 3, 1], [1, 1, 2, 2]
    pe, dpe = ellipse_histograms(Q, fe, a, b, hh, M, 0.5, se)
    pd, dpd = disc_histograms(Q, fd, c, rad, M, sd)
    qe, dqe, qd, dqd = region_histograms(Q, fe, a, b, hh, 0.5, se, fd, c, rad, sd, M)
    for x, y in ((pe, qe), (dpe, dqe), (pd, qd), (dpd, dqd)):
        np.testing.assert_allclose(x, y, atol=1e-14)
    qe, none_e, qd, none_d = region_histograms(Q, fe, a, b, hh, 0.5, se, fd, c, rad, sd, M,
                                               jacobian=False)
    assert none_e is None and none_d is None
    np.testing.assert_allclose(qe, pe, atol=1e-14)


def _problem(seed=0):
    """A bounded nonlinear least-squares problem with a sparse Jacobian (exponential fits)."""
    rng = np.random.default_rng(seed)
    n = 30
    t = np.linspace(0, 1, 12)
    truth = np.concatenate([rng.uniform(0.5, 2.0, n), rng.uniform(-1.5, 1.5, n)])
    y = truth[:n, None] * np.exp(truth[n:, None] * t[None]) + rng.normal(0, 0.01, (n, len(t)))

    def fun(x):
        r = x[:n, None] * np.exp(x[n:, None] * t[None]) - y
        smooth = 0.1 * np.diff(x[:n])
        return np.concatenate([r.reshape(-1), smooth])

    def jac(x):
        e = np.exp(x[n:, None] * t[None])
        rows = np.arange(n * len(t))
        i = np.repeat(np.arange(n), len(t))
        da = e.reshape(-1)
        db = (x[:n, None] * t[None] * e).reshape(-1)
        J1 = sp.csr_matrix((np.concatenate([da, db]), (np.concatenate([rows, rows]),
                                                      np.concatenate([i, n + i]))),
                           shape=(n * len(t), 2 * n))
        D = sp.diags([-0.1, 0.1], [0, 1], shape=(n - 1, n))
        return sp.vstack([J1, sp.hstack([D, sp.csr_matrix((n - 1, n))])]).tocsr()

    lo = np.concatenate([np.full(n, 0.0), np.full(n, -1.0)])     # some rates hit the bound
    hi = np.concatenate([np.full(n, 1.8), np.full(n, 1.0)])
    return fun, jac, np.full(2 * n, 0.5), (lo, hi)


def test_levenberg_marquardt_reaches_the_bounded_optimum_of_least_squares():
    fun, jac, x0, bounds = _problem()
    ref = least_squares(fun, x0, jac=jac, bounds=bounds, method="trf", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12, max_nfev=500)
    sol = levenberg_marquardt(fun, jac, x0, bounds, max_nfev=100, xtol=1e-10, ftol=1e-12)
    assert sol.status in (2, 3, 4), sol.message
    assert sol.nfev <= 100
    lo, hi = bounds
    assert np.all(sol.x >= lo) and np.all(sol.x <= hi)
    assert ((sol.x == lo) | (sol.x == hi)).any()           # the bounds were active
    assert sol.cost <= ref.cost * (1 + 1e-6) + 1e-12
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-4)
    assert sol.cost == pytest.approx(0.5 * np.sum(fun(sol.x) ** 2))


def test_levenberg_marquardt_stops_at_its_budget_with_status_0():
    fun, jac, x0, bounds = _problem(1)
    sol = levenberg_marquardt(fun, jac, x0, bounds, max_nfev=3, xtol=1e-14, ftol=1e-14)
    assert sol.status == 0 and sol.nfev == 3
    assert sol.cost < 0.5 * np.sum(fun(x0) ** 2)


def _result(uv, fwd, bwd, radius=10.0, regions=3):
    T1, P = uv.shape[:2]
    return SegmentResult(uv=uv, distance=np.full((T1, regions), 0.1),
                         hidden=np.zeros((T1, regions), bool), beta=np.zeros((T1, regions)),
                         status=2, message="", nfev=1, cost=0.0,
                         passes=(fwd, bwd), point_radius=np.full((T1, P), radius))


def test_passes_that_part_ways_and_fast_points_are_lost():
    model = build_model(["hip.L", "knee.L"])            # femur and two discs
    T = 10
    t = np.arange(T + 1)[:, None, None] / T
    uv = (1 - t) * np.array([[100.0, 100.0], [100.0, 150.0]]) + t * np.array([[120.0, 100.0],
                                                                               [120.0, 150.0]])
    fwd = uv[1:-1].copy()
    bwd = uv[1:-1].copy()
    conf, lost = point_confidence(model, _result(uv, fwd, bwd))
    assert not lost.any() and conf.min() > 0.9
    # the backward pass lost the knee at frames 4-6: 3 disc radii from the forward one
    bwd[3:6, 1] += (0.0, 30.0)
    conf, lost = point_confidence(model, _result(uv, fwd, bwd))
    assert lost[4:7, 1].all() and not lost[:, 0].any() and lost.sum() == 3
    off = ConfidenceOptions(disagreement_scale=0.0)
    assert not point_confidence(model, _result(uv, fwd, bwd), off)[1].any()
    # the same motion ten times faster: one disc radius per frame
    fast = uv.copy()
    fast[:, :, 0] = 100.0 + 10 * (uv[:, :, 0] - 100.0)
    conf, lost = point_confidence(model, _result(fast, fast[1:-1], fast[1:-1]))
    assert lost[1:-1].all() and not lost[[0, -1]].any()
    conf, lost = point_confidence(model, _result(fast, fast[1:-1], fast[1:-1]),
                                  ConfidenceOptions(speed_scale=0.0))
    assert not lost.any()


@pytest.mark.parametrize("T", [4, 6, 20])
def test_a_fast_point_is_kept_between_close_keyframes_and_lost_between_far_ones(T):
    """0.9 disc radii a frame: lost over 20 frames; over 4 or 6 frames its travel, judged
    over speed_min_frames (11), is within reach; speed_min_frames 0 loses it at any length."""
    model = build_model(["hip.L", "knee.L"])
    t = np.arange(T + 1)[:, None, None] / T
    start = np.array([[100.0, 100.0], [100.0, 150.0]])
    uv = start + t * np.array([9.0 * T, 0.0])                 # 9 px a frame, radius 10
    res = _result(uv, uv[1:-1].copy(), uv[1:-1].copy())
    conf, lost = point_confidence(model, res)
    assert lost[1:-1].all() == (T > 11) and lost[1:-1].any() == (T > 11)
    conf0, lost0 = point_confidence(model, res, ConfidenceOptions(speed_min_frames=0.0))
    assert lost0[1:-1].all()
    if T <= 11:
        # the factor is the speed check's at the travel over 11 frames
        speed = 9.0 * T / 11.0 / 10.0
        expected = 1.0 / (1.0 + (speed / 0.7) ** 8)
        np.testing.assert_allclose(conf[1:-1], expected, rtol=1e-9)


def test_a_hidden_bone_lowers_the_confidence_of_both_its_points():
    model = build_model(["hip.L", "knee.L"])
    T = 10
    t = np.arange(T + 1)[:, None, None] / T
    uv = (1 - t) * np.array([[100.0, 100.0], [100.0, 150.0]]) + t * np.array([[120.0, 100.0],
                                                                               [120.0, 150.0]])
    res = _result(uv, uv[1:-1], uv[1:-1])
    res.hidden[4, 0] = True                              # the femur at frame 4
    conf, lost = point_confidence(model, res)
    ref, _ = point_confidence(model, res, ConfidenceOptions(neighbour_hidden=1.0))
    np.testing.assert_allclose(conf[4], 0.6 * ref[4])
    np.testing.assert_allclose(np.delete(conf, 4, axis=0), np.delete(ref, 4, axis=0))
    res.distance[4, 1:] = 0.2            # and a worse match there: lost
    assert point_confidence(model, res)[1][4].all()
    assert not point_confidence(model, res, ConfidenceOptions(neighbour_hidden=1.0))[1][4].any()


@pytest.mark.parametrize("width", [2, 40])
def test_damped_normal_solve_matches_a_dense_solve_on_narrow_and_wide_bands(width):
    from solvers.tracking.solve import _Band

    rng = np.random.default_rng(width)
    n = 60
    perm = rng.permutation(n)                  # hide the band: the ordering must find it
    rows, cols = [], []
    for i in range(n):
        for j in range(max(0, i - width), min(n, i + width + 1)):
            if rng.random() < 0.6 or i == j:
                rows.append(perm[i])
                cols.append(perm[j])
    B = sp.csr_matrix((rng.normal(size=len(rows)), (rows, cols)), shape=(n, n))
    A = (B.T @ B).tocoo()
    band = _Band(A, n)
    assert band.banded == (width == 2)
    keep = np.ones(n)
    keep[[3, 17]] = 0.0                        # an active set: held unknowns
    damp = 0.1 * np.abs(A.diagonal()) * keep + (1 - keep)
    b = rng.normal(size=n) * keep
    K = np.diag(keep)
    dense = K @ A.toarray() @ K + np.diag(damp)
    np.testing.assert_allclose(band.solve(A, keep, damp, b), np.linalg.solve(dense, b),
                               rtol=1e-8, atol=1e-10)
