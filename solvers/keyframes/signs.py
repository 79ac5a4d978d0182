"""Depth signs of the bones and the first 3D poses built from them.

Given a keyframe's root depth and the bone lengths, each bone's child lies on
its image ray at one of the two depths ``Z-``, ``Z+`` where its distance to
the parent equals the bone length (paper §4: the sign of ``dZ``).  A hint
keeps the roots whose ``dZ`` has its sign (``|dZ| < parallel_m`` for
"parallel").  Under perspective both roots can satisfy a hint (a nearly
parallel bone off the optical axis); those and the unhinted bones are chosen
per limb by enumeration, scoring each candidate pose by

* joint limits of the skeleton's inverse kinematics (a knee bent backwards
  shows up as a hip twisted by ~180 degrees),
* ground contacts (the sole's height above the ground, when the ground is
  known),
* feasibility (a bone seen longer than its length),
* the foreshortening likelihood (:func:`depth_log_likelihood`).

Symmetry holds by construction (paired bones share a length).  A bone is
reported ambiguous when flipping it alone moves it a lot yet costs almost
nothing.  :func:`search_depths` then searches each keyframe's depth again
with the signs fixed.
"""

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy.special import log_ndtr

from .. import names
from ..skeleton.definition import DOF_LOWER, DOF_UPPER, N_ROOT_DOFS
from ..skeleton.ik import inverse_kinematics
from .density import log_density
from .problem import HINT_CHILD_FARTHER, HINT_CHILD_NEARER, HINT_NONE, HINT_PARALLEL

__all__ = ["CHAINS", "SignChoice", "build_points", "choose_signs", "depth_log_likelihood", "search_depths"]

_P = names.POINT_INDEX
_B = names.BONE_INDEX
N_BONES = len(names.BONES)

# limbs whose unhinted signs are enumerated together (pelvis.R follows pelvis.L)
CHAINS = (
    ("trunk", ("pelvis.L", "back")),
    ("head", ("neck", "head")),
    ("leg.L", ("femur.L", "tibia.L", "metatarsal.L")),
    ("leg.R", ("femur.R", "tibia.R", "metatarsal.R")),
    ("arm.L", ("clavicle.L", "humerus.L", "radius.L")),
    ("arm.R", ("clavicle.R", "humerus.R", "radius.R")),
)
# Chains scored in one batch (one inverse-kinematics call): given the trunk,
# the head's and the legs' joint angles and scores do not depend on each
# other's signs, so choosing them together is choosing them in turn.  The arms
# are not independent (the shoulder line turns the thorax), so each goes alone.
CHAIN_GROUPS = (("trunk",), ("head", "leg.L", "leg.R"), ("arm.L",), ("arm.R",))
# bones built parent first after the hips
_ORDER = [b for b in names.BONES if not b.startswith("pelvis.")]
# default directions (camera frame, y down) for points that are not annotated
_DOWN = np.array([0.0, 1.0, 0.0])
_DEFAULT_DIR = {b: (-_DOWN if b in ("back", "neck", "head") else
                    np.array([1.0, 0.0, 0.0]) if b.endswith(".L") and b.startswith("clavicle") else
                    np.array([-1.0, 0.0, 0.0]) if b.startswith("clavicle") else
                    np.array([0.0, 0.0, -1.0]) if b.startswith("metatarsal") else _DOWN)
                for b in names.BONES}


def _levels():
    """Bones of ``_ORDER`` grouped by depth in the tree: (bones, parents, children, default dirs)."""
    depth = {_P["pelvis"]: 0, _P["hip.L"]: 0, _P["hip.R"]: 0}
    groups = {}
    for bone in _ORDER:
        pa, ch = (_P[n] for n in names.BONE_ENDS[bone])
        depth[ch] = depth[pa] + 1
        groups.setdefault(depth[ch], []).append(bone)
    return [(np.array([_B[b] for b in bs]), np.array([_P[names.BONE_ENDS[b][0]] for b in bs]),
             np.array([_P[names.BONE_ENDS[b][1]] for b in bs]), np.array([_DEFAULT_DIR[b] for b in bs]))
            for _, bs in sorted(groups.items())]


_LEVELS = _levels()

SIGMA_LIMIT = 0.15      # rad of joint-limit violation worth one unit of score
SIGMA_GROUND = 0.05     # m of sole height error worth one unit
SIGMA_EXCESS = 0.02     # m of a bone seen longer than its length worth one unit
EXCESS_LEAN = 0.35      # depth change of a hinted bone seen too long, fraction of its length
AMBIGUOUS_SCORE = 1.0   # flipping costs less than this: ambiguous
AMBIGUOUS_DZ = 0.25     # ... and matters: |dZ| above this fraction of the length


@dataclass
class SignChoice:
    """Signs chosen for every bone at every keyframe.

    Attributes
    ----------
    signs : ndarray of int8 (K, 17)
        Root choice of each bone (+1 the far root, -1 the near one), for
        :func:`build_points`; where a hint allows one root only, unused.
    points : ndarray (K, 18, 3)
        Camera-frame poses built with these signs (m).
    score : ndarray (K,)
    ambiguous : dict of int to list of str
        Keyframe index -> unhinted bones whose sign the evidence barely decides.
    """

    signs: np.ndarray
    points: np.ndarray
    score: np.ndarray
    ambiguous: dict


def _pick(Zm, Zp, Zpar, code, choice, par):
    """Root of each candidate: the one the hint allows, else ``choice`` (+1 far, -1 near).

    Returns the chosen depth and whether both roots were allowed.
    """
    dm, dp = Zm - Zpar, Zp - Zpar
    far = code == HINT_CHILD_FARTHER
    near = code == HINT_CHILD_NEARER
    par_ = code == HINT_PARALLEL
    unhinted = ~(far | near | par_)
    ok_m = (far & (dm > 0)) | (near & (dm < 0)) | (par_ & (np.abs(dm) <= par)) | unhinted
    ok_p = (far & (dp > 0)) | (near & (dp < 0)) | (par_ & (np.abs(dp) <= par)) | unhinted
    both = ok_m & ok_p
    # neither allowed (noise): the root nearer to satisfying the hint
    near_ok = np.where(far | near, dp > dm, np.abs(dp) < np.abs(dm))
    take_p = np.where(both, choice > 0, ok_p | (~ok_m & near_ok))
    return np.where(take_p, Zp, Zm), both


def build_points(rays, observed, root_depth, lengths, codes, choice, parallel_m=0.03, honour_hints=False):
    """Camera-frame poses from rays, root depths, lengths, hints and root choices.

    Each annotated child lies on its ray at one of the two depths ``Z-`` and
    ``Z+`` (``Z- <= Z+``) at the bone's length from its parent.  A hint keeps
    the roots that give ``dZ`` its sign (``|dZ| <= parallel_m`` for
    "parallel"); where it keeps both, or for an unhinted bone, ``choice``
    picks one.

    Parameters
    ----------
    rays : ndarray (B, 18, 3)
        ``(x/z, y/z, 1)`` of each annotated point (anything where not annotated).
    observed : ndarray of bool (B, 18)
    root_depth : ndarray (B,)
        Depth of the pelvis (m).
    lengths : ndarray (17,) or (B, 17)
    codes : ndarray (B, 17)
        ``HINT_*`` codes.
    choice : ndarray (B, 17)
        +1 the far root, -1 the near root (pelvis.L: hip.L farther or nearer).
    honour_hints : bool
        Where no root lies on a depth hint's side, put the child there anyway
        (``EXCESS_LEAN`` of the bone's length off the parent's depth, off its
        length): for the start of step 2, not for scoring.

    Returns
    -------
    X : ndarray (B, 18, 3)
    excess : ndarray (B, 17)
        How much longer than its length each bone is seen (m, >= 0).
    free : ndarray of bool (B, 17)
        Both roots were allowed (``choice`` decided).
    """
    B = rays.shape[0]
    L = np.broadcast_to(np.asarray(lengths, float), (B, N_BONES))
    X = np.zeros((B, len(names.POINTS), 3))
    excess = np.zeros((B, N_BONES))
    free = np.zeros((B, N_BONES), bool)
    P, HL, HR = _P["pelvis"], _P["hip.L"], _P["hip.R"]
    # pelvis ray: annotated, else midway between the hips
    rP = rays[:, P].copy()
    both = observed[:, HL] & observed[:, HR]
    fill = ~observed[:, P] & both
    rP[fill] = 0.5 * (rays[fill, HL] + rays[fill, HR])
    Z = root_depth
    X[:, P] = Z[:, None] * rP
    # hips: X_L = (Z + d) r_L, X_R = (Z - d) r_R, |X_L - X_R| = 2 l
    iL, iR = _B["pelvis.L"], _B["pelvis.R"]
    lp = L[:, iL]
    rL, rR = rays[:, HL], rays[:, HR]
    a = np.einsum("bi,bi->b", rL + rR, rL + rR)
    bq = Z * np.einsum("bi,bi->b", rL - rR, rL + rR)
    c = Z ** 2 * np.einsum("bi,bi->b", rL - rR, rL - rR) - 4 * lp ** 2
    disc = bq ** 2 - a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    # the hip.L depth change is d; pelvis.R's hint speaks of -d
    code = np.where(codes[:, iL] != HINT_NONE, codes[:, iL],
                    np.where(codes[:, iR] == HINT_PARALLEL, HINT_PARALLEL, -codes[:, iR]))
    d, free[:, iL] = _pick((-bq - sq) / a, (-bq + sq) / a, 0.0, code, choice[:, iL], parallel_m)
    excess[:, iL] = np.where(disc < 0, np.sqrt(np.maximum(-disc, 0.0)) / np.maximum(a, 1e-12), 0.0)
    XL = (Z + d)[:, None] * rL
    XR = (Z - d)[:, None] * rR
    mid = 0.5 * (XL + XR)
    half = 0.5 * (XL - XR)
    hn = np.linalg.norm(half, axis=-1, keepdims=True)
    half = half / np.maximum(hn, 1e-12) * lp[:, None]
    # without both hips, the hip line is level and across the image
    lateral = np.broadcast_to([1.0, 0.0, 0.0], (B, 3)) * lp[:, None]
    half = np.where(both[:, None], half, lateral)
    centre = np.where(both[:, None], mid, X[:, P])
    X[:, P] = centre
    X[:, HL] = centre + half
    X[:, HR] = centre - half
    # the bones of one level of the tree at once (their parents are placed)
    for i, pa, ch, dflt_dir in _LEVELS:
        Xp = X[:, pa]
        r = rays[:, ch]
        Li = L[:, i]
        rr = np.einsum("bni,bni->bn", r, r)
        rx = np.einsum("bni,bni->bn", r, Xp)
        disc = rx ** 2 - rr * (np.einsum("bni,bni->bn", Xp, Xp) - Li ** 2)
        sq = np.sqrt(np.maximum(disc, 0.0))
        ci = codes[:, i]
        Zc, fr = _pick((rx - sq) / rr, (rx + sq) / rr, Xp[..., 2], ci, choice[:, i], parallel_m)
        # No root on the hinted side: the bone is seen longer than its length
        # (lengths still a little short, both roots merge at dZ ~ 0), or,
        # off the optical axis, both roots fall on one side of the parent.
        # Put the child on the hinted side anyway, EXCESS_LEAN of the length
        # deep: step 2's stiff hinges would hold a start on the wrong side at
        # dZ = 0 (measured on the recorded motions: tibias hinted
        # "parent_closer" with dZ = 6-15 cm started so; docs/design/keyframes.md).
        if honour_hints:
            sgn = np.where(ci == HINT_CHILD_FARTHER, 1.0, np.where(ci == HINT_CHILD_NEARER, -1.0, 0.0))
            lean = np.maximum(EXCESS_LEAN * Li, 2.0 * parallel_m)
            wrong = (sgn != 0) & (sgn * (Zc - Xp[..., 2]) < parallel_m)
            Zc = np.where(wrong, Xp[..., 2] + sgn * lean, Zc)
        on_ray = Zc[..., None] * r
        obs = observed[:, ch]
        X[:, ch] = np.where(obs[..., None], on_ray, Xp + Li[..., None] * dflt_dir)
        free[:, i] = fr & obs
        bad = obs & (disc < 0)
        if bad.any():
            d = on_ray - Xp
            excess[:, i] = np.where(bad, np.sqrt(np.einsum("bni,bni->bn", d, d)) - Li, 0.0)
    return X, np.maximum(excess, 0.0), free


def _limit_score(X):
    """Joint-limit violation score of each pose (B,)."""
    q = inverse_kinematics(X)
    v = np.maximum(q - DOF_UPPER, 0.0) + np.maximum(DOF_LOWER - q, 0.0)
    v = v[..., N_ROOT_DOFS:]
    return np.sum((v / SIGMA_LIMIT) ** 2, axis=-1)


def _score(X, excess, ground_fn):
    s = _limit_score(X) + np.sum((excess / SIGMA_EXCESS) ** 2, axis=-1)
    if ground_fn is not None:
        s = s + ground_fn(X)
    return s


def choose_signs(rays, observed, root_depth, lengths, hints, ground_fn=None, sweeps=2, previous=None,
                 parallel_m=0.03, noise=None):
    """Choose the depth root of every bone at every keyframe.

    Parameters
    ----------
    rays, observed : see :func:`build_points` (one row per keyframe)
    root_depth : ndarray (K,)
    lengths : ndarray (17,)
    hints : ndarray (K, 17)
    ground_fn : callable, optional
        ``ground_fn(X, keys)`` scores camera-frame poses (B, 18, 3) of the
        keyframes ``keys`` (B,) against the ground contacts; None when the
        ground is unknown.
    sweeps : int
        Passes of per-limb enumeration.
    previous : ndarray (K, 17), optional
        Choices to start from (e.g. an earlier pass without the ground).
    noise : float, optional
        Image noise (normalised units): also score each pose by its
        foreshortening likelihood (:func:`depth_log_likelihood`).

    Returns
    -------
    SignChoice
    """
    K = rays.shape[0]
    choice = np.ones((K, N_BONES), np.int8) if previous is None else previous.copy()
    codes = np.asarray(hints)

    def evaluate(keys, cand, scored=True):
        X, ex, fr = build_points(rays[keys], observed[keys], root_depth[keys], lengths, codes[keys], cand,
                                 parallel_m)
        if not scored:
            return None, X, fr
        g = None
        if ground_fn is not None:
            g = lambda P: ground_fn(P, keys)      # noqa: E731
        sc = _score(X, ex, g)
        if noise is not None:
            # of two roots the less foreshortened bone is the likelier
            sc = sc - 2.0 * depth_log_likelihood(X, rays[keys], observed[keys], lengths, noise)
        return sc, X, fr

    keys_all = np.arange(K)
    _, X, free = evaluate(keys_all, choice, scored=False)
    free[:, _B["pelvis.R"]] = False
    chains = {name: [_B[b] for b in bones] for name, bones in CHAINS}
    for _ in range(sweeps if free.any() else 0):
        for group in CHAIN_GROUPS:
            keys, cands, tags = [], [], []
            for c, name in enumerate(group):
                idx = chains[name]
                for k in range(K):
                    fb = [i for i in idx if free[k, i]]
                    if not fb:
                        continue
                    for combo in product((1, -1), repeat=len(fb)):
                        s = choice[k].copy()
                        s[fb] = combo
                        keys.append(k)
                        cands.append(s)
                        tags.append(c)
            if not keys:
                continue
            keys, tags = np.array(keys), np.array(tags)
            sc, _, _ = evaluate(keys, np.array(cands))
            new = choice.copy()
            for c, name in enumerate(group):
                idx = chains[name]
                for k in np.unique(keys[tags == c]):
                    m = np.flatnonzero((keys == k) & (tags == c))
                    new[k, idx] = cands[m[np.argmin(sc[m])]][idx]
            choice = new
        _, X, free = evaluate(keys_all, choice, scored=False)
        free[:, _B["pelvis.R"]] = False
    ambiguous = {}
    score = np.zeros(K)
    ks, bs = np.nonzero(free)
    if len(ks):
        # flip each free bone alone: ambiguous when it matters yet costs little
        cand = [choice[k].copy() for k in range(K)]
        for k, b in zip(ks, bs):
            s = choice[k].copy()
            s[b] = -s[b]
            cand.append(s)
        sc_all, X_all, _ = evaluate(np.concatenate([keys_all, ks]), np.array(cand))
        score, sc, Xf = sc_all[:K], sc_all[K:], X_all[K:]
        pc = np.array([_P[names.BONE_ENDS[names.BONES[b]][1]] for b in bs], int)
        moved = np.linalg.norm(Xf[np.arange(len(ks)), pc] - X[ks, pc], axis=-1)
        L = np.broadcast_to(lengths, (K, N_BONES))[ks, bs]
        amb = (sc - score[ks] < AMBIGUOUS_SCORE) & (moved > 2 * AMBIGUOUS_DZ * L)
        for k, b in zip(ks[amb], bs[amb]):
            ambiguous.setdefault(int(k), []).append(names.BONES[b])
    return SignChoice(choice, X, score, ambiguous)


def depth_log_likelihood(X, rays, observed, lengths, noise):
    """Log-likelihood of camera-frame poses' depths from their projected bone lengths.

    The sign-free step's likelihood (:mod:`.density`, :mod:`.signfree`),
    evaluated with each bone at its depth in the poses ``X``: it peaks just
    before the depth where the least foreshortened bone would have to be
    longer than it is.

    Parameters
    ----------
    X : ndarray (B, 18, 3)
        Poses built on the rays (:func:`build_points`).
    rays, observed : as for :func:`build_points`
    lengths : ndarray (17,)
    noise : float
        Image noise in normalised units (pixels / focal length).

    Returns
    -------
    ndarray (B,)
    """
    from .signfree import PAIRS, TRUNK_PAIRS
    pa = np.array([p[0] for p in PAIRS])
    ch = np.array([p[1] for p in PAIRS])
    Lp = np.array([lengths[p[4]] * p[3] for p in PAIRS])
    ok = (observed[:, pa] | (pa == _P["pelvis"])[None, :]) & observed[:, ch]
    Zb = 0.5 * (X[:, pa, 2] + X[:, ch, 2])
    du = np.linalg.norm(rays[:, ch, :2] - rays[:, pa, :2], axis=-1)
    rho = Zb * du / Lp
    s = np.sqrt(2.0) * noise * Zb / Lp
    ll = log_density(rho, s) + np.log(np.maximum(Zb, 1e-9) / Lp)
    ll = np.where(TRUNK_PAIRS[None, :], log_ndtr((1.0 - rho) / s), ll)
    return np.sum(np.where(ok, ll, 0.0), axis=-1)


def search_depths(rays, observed, root_depth, lengths, hints, choice, ground_fn, noise,
                  parallel_m=0.03, lo=0.6, hi=1.5, n=91):
    """Root depths of the signed poses: on the ground where there are contacts.

    Step 1 fixes each keyframe's depth without signs and under scaled
    orthography; once the signs are chosen, each keyframe's depth is searched
    again with the full perspective construction, maximising
    :func:`depth_log_likelihood` plus, at keyframes with ground contacts (and a
    known ground), the contact points' distance to their sole heights.  A 1-D
    grid over ``root_depth * [lo, hi]``, then a parabolic refinement.

    Parameters
    ----------
    ground_fn : callable or None
        As for :func:`choose_signs`.
    noise : float
        Image noise (normalised units) for the likelihood.

    Returns
    -------
    ndarray (K,)
    """
    Z = np.asarray(root_depth, float).copy()
    K = len(Z)
    grid = np.exp(np.linspace(np.log(lo), np.log(hi), n))
    kk = np.repeat(np.arange(K), n)
    zz = (Z[:, None] * grid[None, :]).ravel()
    X, ex, _ = build_points(rays[kk], observed[kk], zz, lengths, hints[kk], choice[kk], parallel_m)
    sc = -2.0 * depth_log_likelihood(X, rays[kk], observed[kk], lengths, noise)
    sc = sc + np.sum((ex / SIGMA_EXCESS) ** 2, axis=-1)
    if ground_fn is not None:
        sc = sc + ground_fn(X, kk)
    sc = sc.reshape(K, n)
    best = np.argmin(sc, axis=1)
    lg = np.log(grid)
    for k in range(K):
        b = best[k]
        z = lg[b]
        if 0 < b < n - 1:
            y0, y1, y2 = sc[k, b - 1:b + 2]
            den = y0 - 2 * y1 + y2
            if den > 0:
                z = lg[b] + 0.5 * (y0 - y2) / den * (lg[1] - lg[0])
        Z[k] = Z[k] * np.exp(z)
    return Z
