"""Kernel-weighted HSV histograms of image regions and their Jacobians.

A region is an ellipse laid along a bone (or a disc around a lone point).  The
pixels stay where they are and the kernel moves over them (Hager, Dewan and
Stewart's kernel formulation): the histogram

    p_m(state) = sum_i K(x_i; state) [bin(x_i) = m] / sum_i K(x_i; state)

is differentiable in the region's state because the Epanechnikov weights
``K = max(0, 1 - r^2)`` are, and every pixel's bin is fixed.  Pixels are taken
on a grid of ``stride`` pixels anchored at the image origin, so the pixel set is
a function of the state alone (the kernel vanishes on the ellipse's rim: the
histogram is continuous as pixels enter and leave it).

Bins are computed once per frame (:func:`quantize`); a histogram evaluation
only gathers bin indices and sums kernel weights with ``np.bincount``.
"""

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["HistogramBins", "DEFAULT_BINS", "quantize", "ellipse_histograms",
           "disc_histograms", "region_histograms"]


@dataclass(frozen=True)
class HistogramBins:
    """How HSV colours are binned.

    Chromatic pixels (saturation and value above the thresholds) fall in a
    ``hue x saturation x value`` grid; the others, whose hue is noise, fall in
    ``gray`` bins by value alone (Pérez et al.'s colour-based tracking).

    Attributes
    ----------
    hue, saturation, value : int
        Grid sizes for chromatic pixels.
    gray : int
        Value bins for achromatic pixels.
    min_saturation, min_value : int
        Thresholds (0-255) below which a pixel counts as achromatic.
    """

    hue: int = 8
    saturation: int = 3
    value: int = 3
    gray: int = 4
    min_saturation: int = 40
    min_value: int = 40

    @property
    def count(self):
        """Number of bins M."""
        return self.hue * self.saturation * self.value + self.gray


DEFAULT_BINS = HistogramBins()


_TABLES = {}


def _tables(bins):
    """Lookup tables for :func:`quantize`.

    ``hue, sat, val (256,)`` map each channel to its part of the chromatic bin
    (hue offset, ``s_index * value``, ``v_index``), or to 255 where the
    channel marks the pixel achromatic (saturation or value below its
    threshold), so that the saturated sum of the three parts is the
    chromatic bin (below ``hue * saturation * value``) or 255.  ``gray``
    maps the value to the achromatic bin, which is above every
    chromatic bin: the bin is the minimum of the two.
    """
    if bins not in _TABLES:
        x = np.arange(256)
        hue = ((np.minimum(x, 179) * bins.hue) // 180) * bins.saturation * bins.value
        sat = np.clip((x - bins.min_saturation) * bins.saturation // (256 - bins.min_saturation),
                      0, bins.saturation - 1) * bins.value
        val = np.clip((x - bins.min_value) * bins.value // (256 - bins.min_value), 0, bins.value - 1)
        sat = np.where(x >= bins.min_saturation, sat, 255)
        val = np.where(x >= bins.min_value, val, 255)
        gray = bins.hue * bins.saturation * bins.value + (x * bins.gray) // 256
        _TABLES[bins] = tuple(t.astype(np.uint8) for t in (hue, sat, val, gray))
    return _TABLES[bins]


def quantize(frames, bins=DEFAULT_BINS):
    """Return the bin index of every pixel of every frame.

    Parameters
    ----------
    frames : sequence of ndarray, each (H, W, 3) uint8, BGR (OpenCV order)
    bins : HistogramBins

    Returns
    -------
    ndarray, shape (T, H, W), uint8
        Bin index in ``[0, bins.count)``.
    """
    if bins.count > 255:
        raise ValueError(f"at most 255 histogram bins, got {bins.count}")
    lut_h, lut_s, lut_v, lut_gray = _tables(bins)
    out = np.empty((len(frames),) + frames[0].shape[:2], np.uint8)
    for k, frame in enumerate(frames):
        h, s, v = cv2.split(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV))
        # whole-image uint8 OpenCV calls (see _tables): the chromatic bin or
        # 255 by saturating adds, then the minimum with the gray bin
        chroma = cv2.add(cv2.add(cv2.LUT(h, lut_h), cv2.LUT(s, lut_s)), cv2.LUT(v, lut_v))
        cv2.min(chroma, cv2.LUT(v, lut_gray), dst=out[k])
    return out


def _kernel_sums(Q, frame_index, c, ex, ey, stride, unit, n_bins, n_basis):
    """Per-bin sums of the kernel and of its derivative fields over each region.

    The pixels are those of a grid of step ``stride`` (anchored at the image
    origin) inside each region; ``unit (n, 2, 2)`` maps a pixel's offset from
    ``c`` to the region's unit coordinates ``(u, v)``, in which the kernel is
    ``1 - u^2 - v^2``.  ``ex, ey`` are the half-sizes of the region's bounding
    box (only ``ey`` is used: the rows).

    Only the pixels inside the ellipses are generated: row by row, the
    ellipse's span of columns is solved for (a quadratic in ``x``), so the
    work is proportional to the samples, not to the bounding boxes (a thin
    diagonal bone's box holds several times its samples).

    Returns
    -------
    p : ndarray (n, M)
        Normalised histograms (uniform where no pixel is in the image).
    sums : ndarray (n, M, n_basis) or None
        Per-bin sums of ``u, v`` (``n_basis == 2``) or ``u, v, u^2, uv`` (4).
    Z : ndarray (n,)
        Kernel mass (1 where empty, to divide by).
    empty : ndarray (n,) bool
    """
    n = len(c)
    T, H, W = Q.shape
    s = stride.astype(np.float64)
    u00, u01, u10, u11 = unit[:, 0, 0], unit[:, 0, 1], unit[:, 1, 0], unit[:, 1, 1]
    # r^2 = Sxx qx^2 + 2 Sxy qx qy + Syy qy^2 with S = unit^T unit
    Sxx = u00 * u00 + u10 * u10
    Sxy = u00 * u01 + u10 * u11
    Syy = u01 * u01 + u11 * u11
    iy0 = np.maximum(np.floor((c[:, 1] - 0.5 - ey) / s), 0).astype(np.int64)
    iy1 = np.minimum(np.ceil((c[:, 1] - 0.5 + ey) / s), (H - 1) // stride).astype(np.int64)
    nrow = np.maximum(iy1 - iy0 + 1, 0)
    # one entry per (region, grid row)
    reg = np.repeat(np.arange(n), nrow)
    first = np.cumsum(nrow) - nrow
    iy = iy0[reg] + (np.arange(len(reg)) - first[reg])
    sr = stride[reg]
    y = iy * sr
    qy = y + 0.5 - c[reg, 1]
    a_ = Sxx[reg]
    b_ = Sxy[reg] * qy
    disc = b_ * b_ - a_ * (Syy[reg] * qy * qy - 1.0)
    half = np.sqrt(np.maximum(disc, 0.0)) / a_
    mid = c[reg, 0] - 0.5 - b_ / a_
    # a hair wider than the exact span; the r^2 < 1 test below decides
    srf = sr.astype(np.float64)
    k0 = np.maximum(np.ceil((mid - half) / srf - 1e-9), 0).astype(np.int64)
    k1 = np.minimum(np.floor((mid + half) / srf + 1e-9), (W - 1) // sr).astype(np.int64)
    cnt = np.where(disc > 0, np.maximum(k1 - k0 + 1, 0), 0)
    # per row: the first pixel's unit coordinates and the step along the row,
    # so that per pixel only a repeat and a multiply-add remain
    item_r = reg
    qx0 = k0 * srf + 0.5 - c[item_r, 0]
    U00, U01, U10, U11 = u00[item_r], u01[item_r], u10[item_r], u11[item_r]
    ub = qx0 * U00 + qy * U01
    vb = qx0 * U10 + qy * U11
    base = (frame_index[item_r] * H + y) * W + k0 * sr
    N = int(cnt.sum())
    start = np.cumsum(cnt) - cnt
    j = np.arange(N) - np.repeat(start, cnt)
    u = np.repeat(ub, cnt) + j * np.repeat(srf * U00, cnt)
    v = np.repeat(vb, cnt) + j * np.repeat(srf * U10, cnt)
    pix = np.repeat(base, cnt) + j * np.repeat(sr, cnt)
    item_b = np.repeat(item_r * n_bins, cnt)
    r2 = u * u + v * v
    keep = r2 < 1.0
    if not keep.all():
        u, v, r2, pix, item_b = u[keep], v[keep], r2[keep], pix[keep], item_b[keep]
    index = item_b + Q.reshape(-1)[pix]
    size = n * n_bins
    S = np.bincount(index, weights=1.0 - r2, minlength=size).reshape(n, n_bins)
    sums = None
    if n_basis:
        # one bincount per field (a single bincount over all five with a
        # five times larger table measured twice as slow: cache misses)
        fields = (u, v, u * u, u * v)[:n_basis]
        sums = np.stack([np.bincount(index, weights=f, minlength=size) for f in fields],
                        axis=1).reshape(n, n_bins, n_basis)
    Z = S.sum(axis=1)
    empty = Z <= 0
    Zs = np.where(empty, 1.0, Z)
    p = S / Zs[:, None]
    p[empty] = 1.0 / n_bins
    return p, sums, Zs, empty


def _chain(p, B, coeff, Zs, empty):
    """``dp (n, M, J)`` from basis sums ``B (n, M, k)`` and ``coeff (n, J, k)``."""
    dS = B @ coeff.transpose(0, 2, 1)
    dZ = dS.sum(axis=1)
    dp = (dS - p[:, :, None] * dZ[:, None, :]) / Zs[:, None, None]
    dp[empty] = 0.0
    return dp


def ellipse_histograms(Q, frame_index, a, b, half_height, n_bins, alpha=0.5,
                       stride=1, jacobian=True):
    """Kernel histograms of ellipses laid along bones, with their Jacobians.

    The ellipse is centred at ``(a + b) / 2``; its semi-axis along the bone is
    ``alpha * |b - a|`` and across it ``half_height``.

    Parameters
    ----------
    Q : ndarray (T, H, W) uint8
        Bin images from :func:`quantize`.
    frame_index : ndarray (n,) int
        Frame of ``Q`` for each region.
    a, b : ndarray (n, 2)
        Bone endpoints (pixels, image convention: pixel centres at ``+0.5``).
    half_height : ndarray (n,)
        Semi-axis across the bone (px).
    n_bins : int
    alpha : float or ndarray (n,)
        Semi-axis along the bone as a fraction of the bone length.
    stride : int or ndarray (n,) int
        Pixel sampling step.
    jacobian : bool

    Returns
    -------
    p : ndarray (n, M)
        Normalised histograms (sum 1; uniform where no pixel is in the image).
    dp : ndarray (n, M, 4) or None
        Derivatives with respect to ``(a_x, a_y, b_x, b_y)``.

    Notes
    -----
    With ``u, v`` a pixel's coordinates in the ellipse's unit frame (``d``
    along the bone, ``n`` across it, ``e = b - a``, ``L = |e|``,
    ``A = alpha L``, ``B`` the half-height), ``K = 1 - u^2 - v^2`` and

        dK/dc = (2/A) u d + (2/B) v n
        dK/de = (2/L) u^2 d - (2/L) (B/A - A/B) u v n

    so the Jacobian needs the per-bin sums of only ``u, v, u^2, uv``.
    """
    frame_index = np.asarray(frame_index, np.int64)
    geom = _ellipse_geometry(a, b, half_height, alpha, stride)
    p, sums, Zs, empty = _kernel_sums(Q, frame_index, *geom[:5], n_bins, 4 if jacobian else 0)
    if not jacobian:
        return p, None
    return p, _chain(p, sums, geom[5], Zs, empty)


def _ellipse_geometry(a, b, half_height, alpha, stride):
    """``(c, ex, ey, stride, unit, coeff)`` of ellipses along bones ``a -> b``.

    ``coeff (n, 4, 4)`` maps the per-bin sums of ``u, v, u^2, uv`` to the
    derivatives with respect to ``(a_x, a_y, b_x, b_y)``.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    n = len(a)
    B = np.broadcast_to(np.asarray(half_height, float), (n,))
    alpha = np.broadcast_to(np.asarray(alpha, float), (n,))
    stride = np.broadcast_to(np.asarray(stride, np.int64), (n,))
    e = b - a
    L = np.maximum(np.hypot(e[:, 0], e[:, 1]), 1.0)
    d = e / L[:, None]
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    A = alpha * L
    c = 0.5 * (a + b)
    ex = np.sqrt((A * d[:, 0]) ** 2 + (B * d[:, 1]) ** 2)
    ey = np.sqrt((A * d[:, 1]) ** 2 + (B * d[:, 0]) ** 2)
    unit = np.stack([d / A[:, None], nrm / B[:, None]], axis=1)
    kappa = B / A - A / B
    coeff = np.empty((n, 4, 4))
    for j, (sgn, axis) in enumerate(((-1.0, 0), (-1.0, 1), (1.0, 0), (1.0, 1))):
        # d/da = dK/dc / 2 - dK/de ; d/db = dK/dc / 2 + dK/de
        coeff[:, j, 0] = d[:, axis] / A
        coeff[:, j, 1] = nrm[:, axis] / B
        coeff[:, j, 2] = sgn * 2.0 * d[:, axis] / L
        coeff[:, j, 3] = -sgn * 2.0 * kappa * nrm[:, axis] / L
    return c, ex, ey, stride, unit, coeff


def _disc_geometry(c, radius, stride):
    """``(c, ex, ey, stride, unit, coeff)`` of discs; ``coeff (n, 2, 2)`` for ``(c_x, c_y)``."""
    c = np.asarray(c, float)
    n = len(c)
    R = np.broadcast_to(np.asarray(radius, float), (n,))
    stride = np.broadcast_to(np.asarray(stride, np.int64), (n,))
    unit = np.zeros((n, 2, 2))
    unit[:, 0, 0] = unit[:, 1, 1] = 1.0 / R
    # dK/dc = 2 q / R^2 = (2 / R) (u, v)
    coeff = np.zeros((n, 2, 2))
    coeff[:, 0, 0] = coeff[:, 1, 1] = 2.0 / R
    return c, R, R, stride, unit, coeff


def region_histograms(Q, ellipse_frames, a, b, half_height, alpha, ellipse_stride,
                      disc_frames, c, radius, disc_stride, n_bins, jacobian=True):
    """:func:`ellipse_histograms` and :func:`disc_histograms` in one pass over the pixels.

    One evaluation of a segment needs both; a single gather and one set of
    ``bincount`` calls halve the fixed cost of the many small numpy calls.

    Returns
    -------
    p_ellipse, dp_ellipse, p_disc, dp_disc
        As the two functions return them (``dp`` None without ``jacobian``).
    """
    ge = _ellipse_geometry(a, b, half_height, alpha, ellipse_stride)
    gd = _disc_geometry(c, radius, disc_stride)
    n_e = len(ge[0])
    cat = [np.concatenate([x, y]) for x, y in zip(ge[:5], gd[:5])]
    fi = np.concatenate([np.asarray(ellipse_frames, np.int64).reshape(-1),
                         np.asarray(disc_frames, np.int64).reshape(-1)])
    p, sums, Zs, empty = _kernel_sums(Q, fi, *cat, n_bins, 4 if jacobian else 0)
    if not jacobian:
        return p[:n_e], None, p[n_e:], None
    dpe = _chain(p[:n_e], sums[:n_e], ge[5], Zs[:n_e], empty[:n_e])
    dpd = _chain(p[n_e:], sums[n_e:, :, :2], gd[5], Zs[n_e:], empty[n_e:])
    return p[:n_e], dpe, p[n_e:], dpd


def disc_histograms(Q, frame_index, c, radius, n_bins, stride=1, jacobian=True):
    """Kernel histograms of discs around lone points, with their Jacobians.

    Parameters
    ----------
    Q : ndarray (T, H, W) uint8
    frame_index : ndarray (n,) int
    c : ndarray (n, 2)
        Disc centres (px).
    radius : ndarray (n,)
        Disc radii (px).
    n_bins : int
    stride : int or ndarray (n,) int
    jacobian : bool

    Returns
    -------
    p : ndarray (n, M)
    dp : ndarray (n, M, 2) or None
        Derivatives with respect to ``(c_x, c_y)``.
    """
    frame_index = np.asarray(frame_index, np.int64)
    geom = _disc_geometry(c, radius, stride)
    p, sums, Zs, empty = _kernel_sums(Q, frame_index, *geom[:5], n_bins, 2 if jacobian else 0)
    if not jacobian:
        return p, None
    return p, _chain(p, sums, geom[5], Zs, empty)
