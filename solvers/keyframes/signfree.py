"""Step 1: keyframe depths and bone lengths, without depth signs.

Paper §4, first step: leave out the direction and contact constraints and
solve for each keyframe's root depth ``Z_k`` and the bone lengths, with the
bones' relative depths entering only squared.  Near a keyframe's depth the
view is close to scaled orthographic: a bone of length ``l`` seen ``|du|``
(normalised image units) long at depth ``Z`` has

    dZ^2 = l^2 - (Z |du|)^2 >= 0,

whatever the sign of ``dZ``.  Those equations alone leave each keyframe's
depth free between "every bone foreshortened" and "the least foreshortened
bone parallel to the image", and the lengths bounded only from below.  We
therefore maximise their likelihood: with bone directions uniformly random,
the foreshortening ratio ``rho = Z |du| / l = sqrt(1 - dZ^2 / l^2)`` has the
density of :mod:`.density` (blurred by the image noise), so the depths and the
lengths that make every bone's observed length likely are found together,
with the lengths' anthropometric proportions and the stated height as
priors.  A "parallel" hint says ``|dZ| <= parallel_m``: ``rho`` close to 1.

With the signs known (:mod:`.signs`) the depth of each bone relative to the
root is known too; a second pass uses it (``depth_factor``) instead of the
root depth for every bone, which removes most of the scaled-orthographic
approximation.  The minimisation is L-BFGS on ``K + 11`` unknowns.
"""

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.special import log_ndtr

from .. import names
from .density import log_density
from .energy import DEFAULT_GROUP_LENGTHS, HEIGHT_GROUPS, sole_centre
from .problem import BONE_GROUP, HINT_PARALLEL, N_GROUPS

__all__ = ["SignFreeResult", "solve_sign_free", "normalized_rays", "PAIRS", "pair_depth_factors"]

_P = names.POINT_INDEX
_B = names.BONE_INDEX
# every bone but the pelvis halves, plus hip.R-hip.L (twice pelvis.L: the
# pelvis point is the hips' midpoint): (parent, child, length group, multiple, hinted bone)
PAIRS = [(_P[names.BONE_ENDS[b][0]], _P[names.BONE_ENDS[b][1]], BONE_GROUP[_B[b]], 1.0, _B[b])
         for b in names.BONES if not b.startswith("pelvis.")] + [
    (_P["hip.R"], _P["hip.L"], BONE_GROUP[_B["pelvis.L"]], 2.0, _B["pelvis.L"])]
_PA = np.array([p[0] for p in PAIRS])
_CH = np.array([p[1] for p in PAIRS])
_GR = np.array([p[2] for p in PAIRS])
_MU = np.array([p[3] for p in PAIRS])
_HB = np.array([p[4] for p in PAIRS])
# The trunk's pairs keep their direction in the body (clavicles across it,
# the hips across the pelvis): seen from one side they stay foreshortened in
# every keyframe, so the random-direction density would shorten them.  They
# only bound the depth (a bone cannot look longer than it is); their lengths
# come from the proportions.
TRUNK_PAIRS = np.array([p[4] in (_B["clavicle.L"], _B["clavicle.R"], _B["pelvis.L"]) for p in PAIRS])


@dataclass
class SignFreeResult:
    """Outcome of step 1.

    Attributes
    ----------
    root_depth : ndarray (K,)
        Camera depth of the pelvis at each keyframe (m).
    group_lengths : ndarray (N_GROUPS,)
    log_scale : float
    abs_dz : ndarray (K, len(PAIRS))
        ``sqrt(max(l^2 - (Z |du|)^2, 0))`` of each pair (m).
    nll : float
    iterations : int
    """

    root_depth: np.ndarray
    group_lengths: np.ndarray
    log_scale: float
    abs_dz: np.ndarray
    nll: float
    iterations: int


def _log_density_and_slopes(x, s, h=1e-5):
    """``density.log_density_and_slopes`` in one call of the (elementwise) density.

    The five evaluations (value, two steps in ``x``, two in ``log s``) are
    stacked: the same numbers, a fifth of the calls (the likelihood is
    evaluated some fifty times per L-BFGS run on a few hundred bones).
    """
    x = np.asarray(x, float)
    s = np.broadcast_to(np.asarray(s, float), x.shape)
    hx = h * np.maximum(s, 1e-3)
    se, sm = s * np.exp(h), s * np.exp(-h)
    f = log_density(np.concatenate([x, x + hx, x - hx, x, x]), np.concatenate([s, s, s, se, sm]))
    f0, fp, fm, fsp, fsm = f.reshape(5, *x.shape)
    return f0, (fp - fm) / (2 * hx), (fsp - fsm) / (2 * h)


def normalized_rays(problem, focal):
    """Image points as normalised coordinates ``((u - cx) / f, (v - cy) / f)``: (K, 18, 2)."""
    f = np.broadcast_to(np.asarray(focal, float), (problem.K,))
    return (problem.uv - problem.principal) / f[:, None, None]


def _root_ray(nrm, obs):
    """Normalised image position of the pelvis: the point, or the hips' midpoint."""
    out = nrm[:, _P["pelvis"]].copy()
    miss = ~obs[:, _P["pelvis"]]
    hips = obs[:, _P["hip.L"]] & obs[:, _P["hip.R"]]
    fill = miss & hips
    out[fill] = 0.5 * (nrm[fill, _P["hip.L"]] + nrm[fill, _P["hip.R"]])
    for k in np.flatnonzero(miss & ~hips):
        out[k] = np.nanmean(nrm[k][obs[k]], axis=0)
    return out


def pair_depth_factors(X, root_depth):
    """Mean depth of each pair's ends over the root depth, from camera-frame poses (K, 18, 3)."""
    z = 0.5 * (X[:, _PA, 2] + X[:, _CH, 2])
    return z / root_depth[:, None]


def solve_sign_free(problem, focal, log_scale0, scale_sigma, weights, noise_px=2.0, depth_factor=None,
                    start=None, max_iter=200):
    """Run step 1.

    Parameters
    ----------
    problem : KeyframeProblem
    focal : float or ndarray (K,)
        Focal length(s) to use (the first guess when unknown).
    log_scale0, scale_sigma : float
        Prior on the log scale of the anthropometric lengths.
    weights : Weights
        Length-prior, height and parallel settings.
    noise_px : float
        Image noise the likelihood allows for (pixels).
    depth_factor : ndarray (K, len(PAIRS)), optional
        Depth of each pair over the root depth (second pass); 1 by default.
    start : SignFreeResult, optional
        Warm start.

    Returns
    -------
    SignFreeResult
    """
    K = problem.K
    obs = problem.observed
    f = np.broadcast_to(np.asarray(focal, float), (K,))
    nrm = normalized_rays(problem, f)
    pts = np.nan_to_num(nrm)
    pts[:, _P["pelvis"]] = _root_ray(nrm, obs)
    ok = (obs[:, _PA] | (_PA == _P["pelvis"])[None, :]) & obs[:, _CH]
    du = np.linalg.norm(pts[:, _CH] - pts[:, _PA], axis=-1)
    kk, bb = np.nonzero(ok & (du > 0))
    du = du[kk, bb]
    c = np.ones(len(kk)) if depth_factor is None else np.asarray(depth_factor)[kk, bb]
    par = problem.hints[kk, _HB[bb]] == HINT_PARALLEL
    trunk = TRUNK_PAIRS[bb] & ~par
    par &= ~TRUNK_PAIRS[bb]
    sig_n = np.sqrt(2.0) * noise_px / f[kk]
    mult = _MU[bb]
    grp = _GR[bb]
    w = weights
    height = problem.height_m
    scale0 = np.exp(log_scale0)
    pm = w.parallel_m * mult
    sig_prop = w.length_prior_sign_free

    # initial guess: bones foreshortened by the typical factor
    if start is not None:
        x0 = np.concatenate([np.log(start.root_depth), np.log(start.group_lengths), [start.log_scale]])
    else:
        L0 = scale0 * DEFAULT_GROUP_LENGTHS[grp] * mult
        Z0 = np.full(K, 5.0)
        for k in range(K):
            m = kk == k
            if m.any():
                Z0[k] = 0.85 * np.sum(du[m] * L0[m]) / np.sum(du[m] ** 2)
        x0 = np.concatenate([np.log(Z0), np.log(scale0 * DEFAULT_GROUP_LENGTHS), [log_scale0]])
    iZ = np.arange(K)
    iL = K + np.arange(N_GROUPS)
    iS = K + N_GROUPS
    hg = np.array(HEIGHT_GROUPS)
    heel_given = bool(np.isfinite(problem.sole_heights[0]))   # then the heel does not scale

    def nll(x):
        logZ, logL, logs = x[iZ], x[iL], x[iS]
        Zb = np.exp(logZ[kk]) * c
        Lb = np.exp(logL[grp]) * mult
        rho = Zb * du / Lb
        s = sig_n * Zb / Lb
        ld, dx, dls = _log_density_and_slopes(rho, s)
        # unhinted or signed bones: -log density of the observed length
        val = -ld - np.log(Zb / Lb)
        dZ = -(dx * rho + dls) - 1.0          # d / d log Z
        dL = (dx * rho + dls) + 1.0           # d / d log L
        if trunk.any():
            # probability that the true ratio is at most 1
            t = (1.0 - rho[trunk]) / s[trunk]
            lp = log_ndtr(t)
            dlp = np.exp(-0.5 * t * t - lp) / np.sqrt(2.0 * np.pi)      # d log Phi / d t
            dt = -rho[trunk] / s[trunk] - t                               # d t / d log Z
            val[trunk] = -lp
            dZ[trunk] = -dlp * dt
            dL[trunk] = dlp * dt
        if par.any():
            # "parallel": rho within the band |dZ| <= pm below 1
            q = np.minimum(pm[par] / Lb[par], 0.999)
            root = np.sqrt(1.0 - q * q)
            band = 1.0 - root
            dband = -q * q / root                      # d band / d log L
            mu = 1.0 - 0.5 * band
            v = s[par] ** 2 + band ** 2 / 12.0
            e = rho[par] - mu
            val_p = 0.5 * e * e / v + 0.5 * np.log(v) - np.log(Zb[par])
            dvZ = 2.0 * s[par] ** 2
            dvL = -2.0 * s[par] ** 2 + band * dband / 6.0
            dZ_p = e * rho[par] / v - 0.5 * e * e / v ** 2 * dvZ + 0.5 * dvZ / v - 1.0
            dL_p = (e * (-rho[par] + 0.5 * dband) / v - 0.5 * e * e / v ** 2 * dvL + 0.5 * dvL / v)
            val = np.where(par, 0.0, val)
            dZ = np.where(par, 0.0, dZ)
            dL = np.where(par, 0.0, dL)
            val[par], dZ[par], dL[par] = val_p, dZ_p, dL_p
        total = float(np.sum(val))
        g = np.zeros_like(x)
        g[iZ] += np.bincount(kk, dZ, minlength=K)
        g[iL] += np.bincount(grp, dL, minlength=N_GROUPS)
        # priors: proportions, scale, height
        rp = (logL - logs - np.log(DEFAULT_GROUP_LENGTHS)) / sig_prop
        total += 0.5 * float(rp @ rp)
        g[iL] += rp / sig_prop
        g[iS] -= np.sum(rp) / sig_prop
        rs = (logs - log_scale0) / scale_sigma
        total += 0.5 * rs * rs
        g[iS] += rs / scale_sigma
        if height is not None:
            Lg = np.exp(logL)
            heel = sole_centre(problem.sole_heights, np.exp(logs), problem.sole_lift)[0]
            rh = (np.sum(Lg[hg]) + heel - height) / w.height
            total += 0.5 * rh * rh
            g[iL[hg]] += rh * Lg[hg] / w.height
            if not heel_given:
                g[iS] += rh * (heel - problem.sole_lift[0]) / w.height
        return total, g

    # keep the line search among sensible depths and lengths
    bounds = ([(np.log(0.2), np.log(500.0))] * K
              + [(np.log(0.3 * l), np.log(3.0 * l)) for l in DEFAULT_GROUP_LENGTHS]
              + [(log_scale0 - 1.0, log_scale0 + 1.0)])
    x0 = np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        res = minimize(nll, x0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": max_iter})
    x = res.x
    Z = np.exp(x[iZ])
    Lg = np.exp(x[iL])
    L = Lg[_GR] * _MU
    allk = np.repeat(np.arange(K)[:, None], len(PAIRS), 1)
    du_all = np.linalg.norm(pts[:, _CH] - pts[:, _PA], axis=-1)
    abs_dz = np.sqrt(np.maximum(L[None, :] ** 2 - (Z[allk] * du_all) ** 2, 0.0))
    return SignFreeResult(Z, Lg, float(x[iS]), abs_dz, float(res.fun), int(res.nit))
