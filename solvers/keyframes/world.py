"""World frame of a static camera of unknown pose, from the ground contacts.

The spec's world is gravity-aligned with the ground at ``z = 0``.  With the
camera parametrised as in :mod:`.camera` (centre ``(0, 0, h)``, tilt and roll),
each ground contact's point must sit at its sole height above the ground:

    R[:, 2] . X_cam + h = sole,

three unknowns fitted by least squares to the contact points of the first
3D poses.  Contacts at three or more places not on one line fix the plane;
with fewer, or all on a line, the direction they leave free is taken from a
level camera (strong priors on tilt and roll), and the diagnostics say so.
When the world's up was measured (``camera.world_up``, e.g. from horizontal
scene lines) the tilt and roll priors are centred on it, as wide as its
uncertainty, and the contacts mainly give the height.
"""

from dataclasses import dataclass

import numpy as np

from .camera import static_rotation, _drx, _drz, _rx, _rz, R_LEVEL

__all__ = ["GroundFit", "contact_locations", "fit_ground", "LEVEL_PRIOR_DEG", "FREE_PRIOR_DEG"]

LEVEL_PRIOR_DEG = 2.0          # tilt/roll prior when the contacts cannot fix them
FREE_PRIOR_DEG = (60.0, 10.0)  # tilt, roll priors when they can
MIN_SPREAD_M = 0.15            # contacts closer to a line than this are "on a line"


@dataclass
class GroundFit:
    """Fitted ground of the unknown static camera.

    Attributes
    ----------
    tilt, roll, h : float
        Camera parameters (rad, rad, m).
    mode : str
        ``"plane"`` (contacts fix the ground plane), ``"line"`` (contacts on
        one line: the other direction is level), ``"level"`` (one contact
        place or none: level camera), ``"world_up"`` (tilt and roll from the
        measured up, the height from the contacts), ``"world_up_no_contact"``
        (the same, the lowest foot put on the ground).
    prior_deg : (float, float)
        Tilt and roll prior widths the later steps should keep.
    prior_centre : (float, float)
        Their centres (rad): zero (a level camera), or the measured up's.
    places : int
        Distinct contact places used.
    message : str
    """

    tilt: float
    roll: float
    h: float
    mode: str
    prior_deg: tuple
    places: int
    message: str
    prior_centre: tuple = (0.0, 0.0)


def contact_locations(problem, Xc):
    """Camera-frame contact places: one per ground contact (mean over its keyframes).

    Returns
    -------
    places : ndarray (n, 3)
    samples : list of (ndarray (3,), sole index)
        Every contact point at every keyframe.
    """
    places, samples = [], []
    for c in problem.ground:
        pts = Xc[c.keys, c.point]
        places.append(pts.mean(axis=0))
        samples += [(p, c.sole) for p in pts]
    return np.array(places).reshape(-1, 3), samples


def _spread(places):
    if len(places) < 2:
        return 0.0, 0.0
    c = places - places.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    n = np.sqrt(len(places))
    return s[0] / n, (s[1] / n if len(s) > 1 else 0.0)


def fit_ground(problem, Xc, soles, feet=None):
    """Fit (tilt, roll, h) of the unknown static camera.

    Parameters
    ----------
    problem : KeyframeProblem
        Its ``world_up``, when measured, centres the tilt and roll priors.
    Xc : ndarray (K, 18, 3)
        Camera-frame poses.
    soles : ndarray (2,)
        Heel and ball sole heights (m).
    feet : ndarray of int, optional
        Points to put on the ground when there is no contact at all
        (default: ankles and toes, the lowest one at its sole height).

    Returns
    -------
    GroundFit
    """
    places, samples = contact_locations(problem, Xc)
    # merge places closer than 5 cm (the same footprint in two contacts)
    uniq = []
    for p in places:
        if all(np.linalg.norm(p - q) > 0.05 for q in uniq):
            uniq.append(p)
    s1, s2 = _spread(np.array(uniq).reshape(-1, 3))
    if len(uniq) >= 3 and s2 > MIN_SPREAD_M / 3:
        mode, prior = "plane", FREE_PRIOR_DEG
        msg = f"ground plane fitted to {len(uniq)} contact places"
    elif len(uniq) >= 2 and s1 > MIN_SPREAD_M:
        mode, prior = "line", (LEVEL_PRIOR_DEG, LEVEL_PRIOR_DEG)
        msg = (f"the {len(uniq)} contact places lie on one line: the ground's slope across it "
               "is assumed level (camera without tilt or roll about that line)")
    else:
        mode, prior = "level", (LEVEL_PRIOR_DEG, LEVEL_PRIOR_DEG)
        msg = ("fewer than two distinct ground-contact places: level camera assumed (no tilt, no roll); "
               "mark more ground contacts or give the camera pose for a tilted camera")
    measured = problem.world_up is not None
    centre = (0.0, 0.0)
    if measured:
        from .vanishing import up_tilt_roll
        centre = up_tilt_roll(problem.world_up[0])
        sd = float(problem.world_up[1])
        prior = (sd, sd)
        mode = "world_up"
        msg = (f"camera tilt and roll from the measured world up (±{sd:.1f}°), its height from "
               f"{len(uniq)} ground-contact place{'s' if len(uniq) != 1 else ''}")
    if not samples:
        # no contact: lowest foot point of all keyframes at its sole height
        from .. import names
        idx = [names.POINT_INDEX[p] for p in ("ankle.L", "ankle.R", "toe.L", "toe.R")]
        sole = np.array([0, 0, 1, 1])
        # height along the world's up: the measured one, else a level camera's (-y)
        up = Xc[:, idx] @ problem.world_up[0] if measured else -Xc[:, idx, 1]
        k, j = np.unravel_index(np.argmin(up - soles[sole][None, :]), up.shape)
        samples = [(Xc[k, idx[j]], sole[j])]
        if measured:
            mode = "world_up_no_contact"
            msg = (f"camera tilt and roll from the measured world up (±{sd:.1f}°); no ground contact at any "
                   "keyframe: the lowest foot put on the ground; mark ground contacts for the camera's height")
        else:
            mode = "level"
            msg = ("no ground contact at any keyframe: level camera assumed and the lowest foot put on the "
                   "ground; mark ground contacts for a better ground plane")
    pts = np.array([p for p, _ in samples])
    sl = np.array([soles[s] for _, s in samples])
    st, sr = np.deg2rad(prior)
    t0, r0 = centre
    x = np.array([t0, r0, float(np.mean(sl + pts[:, 1]))])
    # Gauss-Newton on (tilt, roll, h): three unknowns, converges in a few steps
    for _ in range(20):
        tilt, roll, h = x
        R = static_rotation(tilt, roll)
        dRt = _rz(roll) @ _drx(tilt) @ R_LEVEL
        dRr = _drz(roll) @ _rx(tilt) @ R_LEVEL
        r = np.concatenate([pts @ R[:, 2] + h - sl, [(tilt - t0) / st, (roll - r0) / sr]])
        J = np.zeros((len(r), 3))
        J[:len(pts), 0] = pts @ dRt[:, 2]
        J[:len(pts), 1] = pts @ dRr[:, 2]
        J[:len(pts), 2] = 1.0
        J[len(pts), 0] = 1.0 / st
        J[len(pts) + 1, 1] = 1.0 / sr
        dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = x + dx
        if np.abs(dx).max() < 1e-10:
            break
    return GroundFit(float(x[0]), float(x[1]), float(x[2]), mode, prior, len(uniq), msg,
                     (float(t0), float(r0)))


def camera_to_world(Xc, tilt, roll, h):
    """World points of camera-frame points for the static camera (tilt, roll, h)."""
    R = static_rotation(tilt, roll)
    return Xc @ R + np.array([0.0, 0.0, h])
