"""Ground-truth motions: the :class:`Motion` container and procedural motions.

The procedural motions are built so that the skeleton model represents them
exactly (``forward_kinematics(motion.q, motion.lengths) == motion.points``) and
so that their ground contacts are exact: while a foot point is in contact it is
stationary and its sole is at ``z = 0`` (``ankle`` at the heel sole height,
``toe`` at the ball-of-foot sole height).

Construction: the root trajectory and the trunk, neck and arm angles are given
in joint space (piecewise cubic Hermite curves through key values); the feet are
placed in the world (flat on the ground, rolling about the heel or the ball of
the foot, or swinging); each leg is then closed analytically (two-link inverse
kinematics with the knee bending forward), and the whole pose is converted to
joint angles with :func:`solvers.skeleton.ik.inverse_kinematics` and back with
:func:`solvers.skeleton.forward_kinematics`.

World frame: metres, Z up, ground ``z = 0``.  Body frame: ``x`` to the actor's
left, ``y`` to the back, ``z`` up (the actor faces ``-y`` at zero yaw).
"""

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from .. import names
from ..skeleton import DOF_INDEX, N_DOFS, default_bone_lengths, default_sole_heights, forward_kinematics
from ..skeleton.ik import inverse_kinematics

__all__ = ["Motion", "GRAVITY", "procedural_jump", "procedural_walk", "contact_intervals"]

GRAVITY = 9.81  # m/s^2, the formats' gravity (0, 0, -9.81)

_P = names.POINT_INDEX
_B = names.BONE_INDEX
_SOLE_KEY = {"ankle.L": "ankle", "ankle.R": "ankle", "toe.L": "toe", "toe.R": "toe"}
# bones whose points must agree with the model to this tolerance (m)
_REPRESENTABLE_TOL = 1e-9


def contact_intervals(mask, frame_start=1):
    """Continuous runs of True in a per-frame mask, as inclusive frame ranges.

    Parameters
    ----------
    mask : array_like of bool, shape (F,)
    frame_start : int
        Frame number of ``mask[0]``.

    Returns
    -------
    list of (int, int)
        ``(first, last)`` frame numbers of each run, in order.
    """
    m = np.asarray(mask, bool).astype(np.int8)
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(int(a) + frame_start, int(b) + frame_start) for a, b in zip(starts, ends)]


@dataclass(eq=False)
class Motion:
    """A 3D motion of one actor with its ground truth.

    Attributes
    ----------
    name : str
        Short name (``"jump"``, ``"walk"``, ``"cmu_01_01"``...).
    fps : float
        Frame rate (frames/s).
    points : ndarray, shape (F, 18, 3)
        World positions of ``names.POINTS`` (m), Z up, ground ``z = 0``.
    q : ndarray, shape (F, 37), or None
        Generalized coordinates of the skeleton model reproducing ``points``
        exactly (procedural motions); None for recorded data.
    lengths : ndarray, shape (17,)
        Bone lengths in ``names.BONES`` order (m).  For recorded data, the mean
        over frames of the data's own segment lengths.
    sole_heights : dict
        ``{"ankle": m, "toe": m}``: heights of the heel sole below the ankle
        point and of the ball-of-foot sole below the toe point.
    ground_contacts : dict of str to ndarray of bool, shape (F,)
        Ground truth contact of each of ``names.FOOT_CONTACT_POINTS``.
    mass_kg : float
        Body mass (kg).
    height_m : float
        Standing height (m).
    frame_start : int
        Frame number of the first frame (the clip's own numbering, 1 as in
        Blender).
    meta : dict
        Free-form provenance (source file, floor offset, phase times...).
    """

    name: str
    fps: float
    points: np.ndarray
    q: object
    lengths: np.ndarray
    sole_heights: dict
    ground_contacts: dict
    mass_kg: float = 70.0
    height_m: float = 1.75
    frame_start: int = 1
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.points = np.asarray(self.points, dtype=float)
        if self.points.ndim != 3 or self.points.shape[1:] != (len(names.POINTS), 3):
            raise ValueError(f"Motion.points: expected shape (frames, 18, 3), got {self.points.shape}")
        if len(self.points) < 2:
            raise ValueError("Motion.points: at least two frames are needed")
        if not np.all(np.isfinite(self.points)):
            raise ValueError("Motion.points: contains NaN or infinite values")
        F = len(self.points)
        if self.q is not None:
            self.q = np.asarray(self.q, dtype=float)
            if self.q.shape != (F, N_DOFS):
                raise ValueError(f"Motion.q: expected shape ({F}, {N_DOFS}), got {self.q.shape}")
        self.lengths = np.asarray(self.lengths, dtype=float)
        if self.lengths.shape != (len(names.BONES),) or not np.all(self.lengths > 0):
            raise ValueError(f"Motion.lengths: expected 17 positive lengths, got shape {self.lengths.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"Motion.fps: expected a positive frame rate, got {self.fps!r}")
        if set(self.sole_heights) != {"ankle", "toe"}:
            raise ValueError("Motion.sole_heights: expected the keys 'ankle' and 'toe'")
        self.sole_heights = {k: float(v) for k, v in self.sole_heights.items()}
        contacts = {}
        for p in names.FOOT_CONTACT_POINTS:
            m = np.asarray(self.ground_contacts.get(p, np.zeros(F, bool)), dtype=bool)
            if m.shape != (F,):
                raise ValueError(f"Motion.ground_contacts[{p!r}]: expected shape ({F},), got {m.shape}")
            contacts[p] = m
        unknown = set(self.ground_contacts) - set(names.FOOT_CONTACT_POINTS)
        if unknown:
            raise ValueError(f"Motion.ground_contacts: unknown points {sorted(unknown)}; "
                             f"use {', '.join(names.FOOT_CONTACT_POINTS)}")
        self.ground_contacts = contacts
        self.frame_start = int(self.frame_start)

    # ---- views -----------------------------------------------------------
    @property
    def n_frames(self):
        """Number of frames F."""
        return len(self.points)

    @property
    def frames(self):
        """Frame numbers, ndarray (F,) of int: ``frame_start .. frame_start + F - 1``."""
        return self.frame_start + np.arange(self.n_frames)

    @property
    def frame_end(self):
        """Last frame number."""
        return self.frame_start + self.n_frames - 1

    @property
    def times(self):
        """Time of each frame from the first one (s), ndarray (F,)."""
        return np.arange(self.n_frames) / self.fps

    @property
    def duration(self):
        """Time from the first to the last frame (s)."""
        return (self.n_frames - 1) / self.fps

    def point(self, name):
        """Trajectory of one point, ndarray (F, 3) (m)."""
        return self.points[:, _P[name]]

    def bone_lengths_per_frame(self):
        """Segment lengths measured in ``points``, ndarray (F, 17) (m)."""
        return measured_lengths(self.points)

    def sole_height(self, point):
        """Sole height below a foot contact point (``"ankle.L"``...) (m)."""
        return self.sole_heights[_SOLE_KEY[point]]

    def contact_intervals(self, point):
        """Ground contact intervals of a foot point as inclusive frame ranges.

        Returns
        -------
        list of (int, int)
        """
        return contact_intervals(self.ground_contacts[point], self.frame_start)

    def in_flight(self):
        """Frames with no foot point in contact, ndarray (F,) of bool."""
        any_contact = np.zeros(self.n_frames, bool)
        for m in self.ground_contacts.values():
            any_contact |= m
        return ~any_contact

    # ---- derived motions ----------------------------------------------------
    def subclip(self, first, last):
        """Frames ``first..last`` (frame numbers, inclusive) as a Motion numbered from 1.

        ``meta["frame_offset"]`` records how many frames were cut before
        (the original number of new frame ``f`` is ``f + frame_offset``).
        """
        first, last = int(first), int(last)
        if not self.frame_start <= first < last <= self.frame_end:
            raise ValueError(f"subclip: expected {self.frame_start} <= first < last <= {self.frame_end}, "
                             f"got {first}..{last}")
        s = slice(first - self.frame_start, last - self.frame_start + 1)
        offset = self.meta.get("frame_offset", 0) + first - 1
        return replace(self, points=self.points[s].copy(), q=None if self.q is None else self.q[s].copy(),
                       ground_contacts={k: v[s].copy() for k, v in self.ground_contacts.items()},
                       frame_start=1, meta=dict(self.meta, frame_offset=offset))

    def symmetric_lengths(self):
        """``lengths`` with each left/right pair replaced by its mean, ndarray (17,)."""
        return symmetric_lengths(self.lengths)

    def rigidified(self):
        """Return this motion made exactly representable by the skeleton model.

        The joint angles are found by inverse kinematics of ``points`` and the
        points recomputed by forward kinematics with the left/right symmetric
        mean ``lengths``, so bone lengths are constant and symmetric and the
        two hips are symmetric about the pelvis.  Contacts, sole heights and
        the frame range are kept (the soles may leave ``z = 0`` by the
        difference between the data's and the model's geometry).

        Returns
        -------
        Motion
            With ``q`` set and ``meta["rigidified"] = True``.
        """
        L = self.symmetric_lengths()
        q = inverse_kinematics(self.points)
        P = forward_kinematics(q, L)
        meta = dict(self.meta, rigidified=True)
        return replace(self, points=P, q=q, lengths=L, meta=meta,
                       ground_contacts={k: v.copy() for k, v in self.ground_contacts.items()})


def symmetric_lengths(lengths):
    """Bone lengths (17,) with each left/right pair replaced by its mean (a copy)."""
    L = np.array(lengths, float)
    for a, b in names.SYMMETRIC_PAIRS:
        m = 0.5 * (L[_B[a]] + L[_B[b]])
        L[_B[a]] = L[_B[b]] = m
    return L


def measured_lengths(points):
    """Segment lengths of ``points``, ndarray (..., 17) in ``names.BONES`` order (m)."""
    P = np.asarray(points, float)
    a = [_P[f] for f, _ in names.BONE_ENDS.values()]
    b = [_P[t] for _, t in names.BONE_ENDS.values()]
    return np.linalg.norm(P[..., b, :] - P[..., a, :], axis=-1)


# ---------------------------------------------------------------------------
# construction helpers

def _hermite(knots, t):
    """Piecewise cubic Hermite curve through ``knots = [(time, value, velocity)]``."""
    k = np.asarray(knots, float)
    return CubicHermiteSpline(k[:, 0], k[:, 1], k[:, 2])(t)


def _pchip(times, values, t):
    """Shape-preserving C1 curve through key values (flat at extrema, no overshoot)."""
    return PchipInterpolator(np.asarray(times, float), np.asarray(values, float))(t)


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _leg(hip, ankle, forward, l_femur, l_tibia, max_reach=0.999):
    """Knee positions closing the hip-knee-ankle chain, knee bending forward.

    Parameters
    ----------
    hip, ankle : ndarray (F, 3)
    forward : ndarray (F, 3) or (3,)
        Direction the knee points to (projected out of the hip-ankle line).
    l_femur, l_tibia : float
    max_reach : float
        Largest allowed ratio |ankle - hip| / (l_femur + l_tibia).

    Returns
    -------
    ndarray (F, 3)
    """
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1)
    reach = d / (l_femur + l_tibia)
    if np.any(reach > max_reach):
        i = int(np.argmax(reach))
        raise RuntimeError(f"procedural motion: the leg cannot reach its foot at frame index {i} "
                           f"(needs {reach[i]:.4f} of the leg length); lower the pelvis or shorten the step")
    u = d_vec / d[:, None]
    f = np.broadcast_to(forward, u.shape)
    p = _unit(f - np.einsum("ij,ij->i", f, u)[:, None] * u)
    cos_a = (l_femur ** 2 + d ** 2 - l_tibia ** 2) / (2.0 * l_femur * d)
    sin_a = np.sqrt(np.clip(1.0 - cos_a ** 2, 0.0, None))
    return hip + l_femur * (cos_a[:, None] * u + sin_a[:, None] * p)


def _foot_toe(ankle, phi, forward, l_meta):
    """Toe point of a foot pitched ``phi`` below the horizontal (rad)."""
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    return ankle + l_meta * (c * forward - s * np.array([0.0, 0.0, 1.0]))


def _foot_ankle(toe, phi, forward, l_meta):
    """Ankle point of a foot pitched ``phi`` whose toe point is ``toe``."""
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    return toe - l_meta * (c * forward - s * np.array([0.0, 0.0, 1.0]))


def _set(q, dof, values):
    q[:, DOF_INDEX[dof]] = values


def _both(q, dof_suffix, values):
    for side in ("L", "R"):
        _set(q, dof_suffix.replace("*", side), values)


def _assemble(q_upper, lengths, legs):
    """Points of the upper body from ``q_upper`` with the legs replaced.

    Parameters
    ----------
    q_upper : ndarray (F, 37)
        Root and trunk/arm angles (leg angles are ignored).
    legs : dict point name -> ndarray (F, 3)
        ``knee.*``, ``ankle.*``, ``toe.*`` world positions.

    Returns
    -------
    q : ndarray (F, 37)
    points : ndarray (F, 18, 3)
        ``forward_kinematics(q, lengths)``, equal to the constructed points.
    """
    P = forward_kinematics(q_upper, lengths)
    for name, x in legs.items():
        P[:, _P[name]] = x
    q = inverse_kinematics(P)
    out = forward_kinematics(q, lengths)
    err = np.abs(out - P).max()
    if err > _REPRESENTABLE_TOL:
        raise RuntimeError(f"procedural motion is not representable by the skeleton model "
                           f"(forward kinematics differs by {err:.3g} m)")
    return q, out


def _mask(t, intervals, eps=1e-9):
    m = np.zeros(len(t), bool)
    for a, b in intervals:
        m |= (t >= a - eps) & (t <= b + eps)
    return m


def _rng_scale(rng, spread):
    """1 for seed None, else a random factor in [1 - spread, 1 + spread]."""
    return 1.0 if rng is None else float(rng.uniform(1.0 - spread, 1.0 + spread))


def _check_common(fps, height_m, mass_kg):
    if not (np.isfinite(fps) and 5.0 <= fps <= 1000.0):
        raise ValueError(f"fps: expected a frame rate between 5 and 1000, got {fps!r}")
    if not (np.isfinite(height_m) and 1.0 <= height_m <= 2.5):
        raise ValueError(f"height_m: expected a standing height between 1.0 and 2.5 m, got {height_m!r}")
    if not (np.isfinite(mass_kg) and mass_kg > 0):
        raise ValueError(f"mass_kg: expected a positive mass, got {mass_kg!r}")


def _lengths_for_height(height_m):
    """The skeleton model's default bone lengths (17,) and sole heights for ``height_m``."""
    return default_bone_lengths(height_m), default_sole_heights(height_m)


# ---------------------------------------------------------------------------
# the countermovement jump

def procedural_jump(fps=30.0, height_m=1.75, mass_kg=70.0, seed=None, flight_s=0.36,
                    forward_m=0.2):
    """A standing countermovement jump with a ballistic flight phase.

    Phases (times for ``seed=None``): stand (0-0.3 s), countermovement down
    to a crouch (0.85 s) with the arms swinging back, push-off with the heels
    rising (heel-off 1.02 s) and the arms swinging up, take-off from the balls
    of the feet (1.15 s), flight of ``flight_s``, toe-first landing with the
    heels coming down 0.09 s later, absorption crouch, recovery to standing
    and a short hold (about 2.45 s in all).

    During the flight the body keeps its take-off pose and does not rotate,
    so every point, the pelvis and the whole-body centre of mass (for any mass
    distribution) follow exactly the parabola of gravity ``g = 9.81``.

    Parameters
    ----------
    fps : float
        Frame rate (frames/s).
    height_m : float
        Standing height (m); bone lengths and sole heights are the skeleton
        model's defaults for it (``default_bone_lengths(height_m)``).
    mass_kg : float
        Body mass (kg), stored in the motion.
    seed : int or None
        None: the canonical jump.  An int varies crouch depth, arm swing,
        timing and flight time by a few percent (reproducibly).
    flight_s : float
        Flight duration (s), 0.15-0.6; the take-off vertical speed is
        ``g * flight_s / 2``.
    forward_m : float
        Horizontal distance jumped forward (m), 0-0.6.

    Returns
    -------
    Motion
        With ``q`` set, ``meta["phases_s"]`` giving the event times (s from the
        first frame) and ``meta["takeoff_velocity"]`` the pelvis velocity (m/s).
    """
    _check_common(fps, height_m, mass_kg)
    if not 0.15 <= flight_s <= 0.6:
        raise ValueError(f"flight_s: expected a flight time between 0.15 and 0.6 s, got {flight_s!r}")
    if not 0.0 <= forward_m <= 0.6:
        raise ValueError(f"forward_m: expected a forward distance between 0 and 0.6 m, got {forward_m!r}")
    rng = None if seed is None else np.random.default_rng(seed)
    L, sole = _lengths_for_height(height_m)
    s = height_m / 1.75
    lf, lt, lm, lp = L[_B["femur.L"]], L[_B["tibia.L"]], L[_B["metatarsal.L"]], L[_B["pelvis.L"]]
    heel_h, toe_h = sole["ankle"], sole["toe"]
    flight_s = flight_s * _rng_scale(rng, 0.05)
    depth = 0.28 * s * _rng_scale(rng, 0.1)
    arm = _rng_scale(rng, 0.1)

    # event times (s)
    t_cm = 0.30 * _rng_scale(rng, 0.2)
    t_bot = t_cm + 0.55 * _rng_scale(rng, 0.08)
    t_to = t_bot + 0.30
    t_ho = t_to - 0.13
    t_land = t_to + flight_s
    t_hd = t_land + 0.09
    t_lb = t_land + 0.32
    t_rec = t_lb + 0.50
    t_end = t_rec + 0.12
    n = int(np.floor(t_end * fps + 1e-9)) + 1
    t = np.arange(n) / fps

    fwd = np.array([0.0, -1.0, 0.0])      # the actor faces -y (zero yaw)
    up = np.array([0.0, 0.0, 1.0])
    phi0 = np.arcsin((heel_h - toe_h) / lm)   # flat-foot pitch of the ankle->toe line
    phi_to = phi0 + np.deg2rad(42.0)
    foot_x = lp + 0.03 * s
    g = GRAVITY

    # standing and take-off pelvis (legs nearly straight)
    y_st = -0.03 * s
    L_leg = lf + lt
    z_st = heel_h + np.sqrt((0.99 * L_leg) ** 2 - (foot_x - lp) ** 2 - y_st ** 2)
    toe0_y = lm * np.cos(phi0) * fwd[1]
    a_to = np.array([0.0, toe0_y, toe_h]) - lm * (np.cos(phi_to) * fwd - np.sin(phi_to) * up)
    y_to = toe0_y - 0.02 * s
    z_to = a_to[2] + np.sqrt((0.985 * L_leg) ** 2 - (foot_x - lp) ** 2 - (y_to - a_to[1]) ** 2)
    vz = 0.5 * g * flight_s
    vy = -forward_m / flight_s
    disp = np.array([0.0, vy * flight_s, 0.0])      # feet displacement at landing
    z_bot = z_st - depth
    y_bot = y_st + 0.07 * s
    z_lb = z_st - 0.8 * depth
    y_land = y_to + disp[1]

    flight = (t > t_to) & (t < t_land)
    tau = t - t_to

    z = _hermite([(0, z_st, 0), (t_cm, z_st, 0), (t_bot, z_bot, 0), (t_to, z_to, vz),
                  (t_land, z_to, -vz), (t_lb, z_lb, 0), (t_rec, z_st, 0), (t_end, z_st, 0)], t)
    y = _hermite([(0, y_st, 0), (t_cm, y_st, 0), (t_bot, y_bot, 0), (t_to, y_to, vy),
                  (t_land, y_land, vy), (t_lb, y_st + disp[1] + 0.05 * s, 0),
                  (t_rec, y_st + disp[1], 0), (t_end, y_st + disp[1], 0)], t)
    # the flight is the exact parabola (the Hermite piece equals it up to rounding)
    z[flight] = z_to + vz * tau[flight] - 0.5 * g * tau[flight] ** 2
    y[flight] = y_to + vy * tau[flight]

    # joint-space key values: stand, cm start, bottom, take-off, landing, landing
    # bottom, recovered, end (the take-off and landing values are equal: the
    # pose is frozen during the flight)
    kt = [0.0, t_cm, t_bot, t_to, t_land, t_lb, t_rec, t_end]

    def keys(values):
        v = np.asarray(values, float)
        out = _pchip(kt, v, t)
        out[flight] = v[3]
        return out

    q = np.zeros((n, N_DOFS))
    q[:, 0], q[:, 1], q[:, 2] = 0.0, y, z
    pitch = keys([0.0, 0.0, 0.32, -0.04, -0.04, 0.26, 0.02, 0.0])
    back = keys([0.03, 0.03, 0.42, 0.02, 0.02, 0.33, 0.05, 0.03])
    _set(q, "root.pitch", pitch)
    _set(q, "back.flex", back)
    _set(q, "neck.flex", -0.55 * (pitch + back) + 0.05)
    _set(q, "head.nod", keys([0.05, 0.05, 0.1, -0.05, -0.05, 0.1, 0.05, 0.05]))
    _both(q, "humerus.*.flex", arm * keys([0.05, 0.05, -0.85, 2.45, 2.45, 0.55, 0.08, 0.05]))
    _both(q, "humerus.*.abduct", keys([0.12, 0.12, 0.18, 0.22, 0.22, 0.2, 0.13, 0.12]))
    _both(q, "radius.*.flex", keys([0.25, 0.25, 0.35, 0.3, 0.3, 0.7, 0.3, 0.25]))
    _both(q, "clavicle.*.elevate", keys([0.05, 0.05, 0.0, 0.3, 0.3, 0.08, 0.05, 0.05]))

    P_up = forward_kinematics(q, L)
    legs = {}
    for side, sx in (("L", 1.0), ("R", -1.0)):
        a0 = np.array([sx * foot_x, 0.0, heel_h])
        t0 = a0 + lm * (np.cos(phi0) * fwd - np.sin(phi0) * up)
        ankle = np.tile(a0, (n, 1))
        toe = np.tile(t0, (n, 1))
        # heel-off: roll about the ball of the foot
        m = (t > t_ho) & (t <= t_to)
        phi = phi0 + (phi_to - phi0) * _smoothstep((t[m] - t_ho) / (t_to - t_ho))
        ankle[m] = _foot_ankle(np.tile(t0, (m.sum(), 1)), phi, fwd, lm)
        # landing: toes down first, heels follow
        t1, a1 = t0 + disp, a0 + disp
        m = (t >= t_land) & (t < t_hd)
        phi = phi_to + (phi0 - phi_to) * _smoothstep((t[m] - t_land) / (t_hd - t_land))
        toe[m] = t1
        ankle[m] = _foot_ankle(np.tile(t1, (m.sum(), 1)), phi, fwd, lm)
        m = t >= t_hd
        toe[m], ankle[m] = t1, a1
        # flight: the foot rides with the body in its take-off pose
        a_take = _foot_ankle(t0[None], np.array([phi_to]), fwd, lm)[0]
        rel = np.array([0.0, y_to, z_to])
        ankle[flight] = a_take + (np.stack([np.zeros(flight.sum()), y[flight], z[flight]], -1) - rel)
        toe[flight] = t0 + (np.stack([np.zeros(flight.sum()), y[flight], z[flight]], -1) - rel)
        hip = P_up[:, _P[f"hip.{side}"]]
        legs[f"knee.{side}"] = _leg(hip, ankle, fwd, lf, lt)
        legs[f"ankle.{side}"] = ankle
        legs[f"toe.{side}"] = toe
    q, P = _assemble(q, L, legs)

    contacts = {}
    for side in ("L", "R"):
        contacts[f"toe.{side}"] = _mask(t, [(0.0, t_to), (t_land, t_end)])
        contacts[f"ankle.{side}"] = _mask(t, [(0.0, t_ho), (t_hd, t_end)])
    meta = {"phases_s": {"countermovement": t_cm, "bottom": t_bot, "heel_off": t_ho,
                         "takeoff": t_to, "landing": t_land, "heel_down": t_hd,
                         "landing_bottom": t_lb, "recovered": t_rec, "end": t_end},
            "takeoff_velocity": [0.0, vy, vz], "generator": "procedural_jump", "seed": seed}
    return Motion("jump", float(fps), P, q, L, sole, contacts, float(mass_kg),
                  float(height_m), 1, meta)


# ---------------------------------------------------------------------------
# walking

def procedural_walk(fps=30.0, steps=4, height_m=1.75, mass_kg=70.0, seed=None,
                    speed_mps=1.2, step_m=0.6):
    """A few steps of straight level walking along +x.

    The motion starts and ends in double support.  Each stance goes heel
    strike (the foot rolls down about the fixed ankle point), foot flat (ankle
    and toe fixed), heel-off (the foot rolls about the fixed ball of the foot)
    and toe-off (62 % of the stride); the swing foot follows a smooth path with
    ground clearance.  The pelvis bobs, sways and rotates; the thorax
    counter-rotates and the arms swing opposite to the legs.

    Parameters
    ----------
    fps : float
        Frame rate (frames/s).
    steps : int
        Number of heel strikes after the first frame, 1-20.
    height_m, mass_kg : float
        Standing height (m) and body mass (kg).
    seed : int or None
        None: the canonical walk; an int varies speed, step length and arm
        swing by a few percent.
    speed_mps : float
        Walking speed (m/s), 0.5-2.
    step_m : float
        Step length (m) for a 1.75 m actor (scaled with the height), 0.3-0.8.

    Returns
    -------
    Motion
        With ``q`` set; ``meta["heel_strikes_s"]`` lists each foot's heel-strike
        times (s from the first frame).
    """
    _check_common(fps, height_m, mass_kg)
    if not (isinstance(steps, (int, np.integer)) and 1 <= steps <= 20):
        raise ValueError(f"steps: expected an integer between 1 and 20, got {steps!r}")
    if not 0.5 <= speed_mps <= 2.0:
        raise ValueError(f"speed_mps: expected a walking speed between 0.5 and 2 m/s, got {speed_mps!r}")
    if not 0.3 <= step_m <= 0.8:
        raise ValueError(f"step_m: expected a step length between 0.3 and 0.8 m, got {step_m!r}")
    rng = None if seed is None else np.random.default_rng(seed)
    L, sole = _lengths_for_height(height_m)
    sc = height_m / 1.75
    lf, lt, lm, lp = L[_B["femur.L"]], L[_B["tibia.L"]], L[_B["metatarsal.L"]], L[_B["pelvis.L"]]
    heel_h, toe_h = sole["ankle"], sole["toe"]
    step = step_m * sc * _rng_scale(rng, 0.05)
    speed = speed_mps * _rng_scale(rng, 0.05)
    arm = _rng_scale(rng, 0.15)
    Ts = step / speed            # step time
    T = 2.0 * Ts                 # stride time
    FF, HO, TO = 0.08, 0.38, 0.62  # foot flat, heel-off, toe-off (fractions of the stride)
    t_end = steps * Ts + 0.06 * T
    n = int(np.floor(t_end * fps + 1e-9)) + 1
    t = np.arange(n) / fps

    fwd = np.array([1.0, 0.0, 0.0])
    left = np.array([0.0, 1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    yaw0 = np.pi / 2.0            # body -y (forward) -> world +x
    phi0 = np.arcsin((heel_h - toe_h) / lm)
    phi_hs = phi0 - np.deg2rad(22.0)
    phi_to = phi0 + np.deg2rad(45.0)
    d_hs = 0.42 * step           # heel-strike ankle ahead of the pelvis
    foot_w = lp + 0.015 * sc

    # pelvis: forward at constant mean speed with small surges, bob, sway
    # (the left foot strikes at t = 0, the right at t = Ts, ...)
    phase = 2.0 * np.pi * t / T
    x_p = speed * t - 0.012 * sc * np.sin(2.0 * phase)
    # sway towards the stance foot, highest at mid single support (31 % and 81 %)
    y_sway = 0.022 * sc * np.sin(phase - 0.12 * np.pi)
    bob = 0.018 * sc * np.cos(2.0 * phase - 4.0 * np.pi * 0.31)
    # at the left heel strike (phase 0) the left hip leads: a negative yaw offset
    yaw = yaw0 - 0.07 * np.cos(phase)

    def foot_track(t_hs0, x_hs0, side):
        """Ankle, toe and contact masks of one foot with heel strikes t_hs0 + k T."""
        ankle = np.zeros((n, 3))
        toe = np.zeros((n, 3))
        c_ankle = np.zeros(n, bool)
        c_toe = np.zeros(n, bool)
        k0 = int(np.floor((0.0 - t_hs0) / T)) - 1
        k1 = int(np.ceil((t_end - t_hs0) / T)) + 1
        y_side = side * foot_w
        omega_hs = 2.2 * (phi0 - phi_hs) / (FF * T)   # foot slap angular speed at heel strike
        omega_to = 2.0 * (phi_to - phi0) / ((TO - HO) * T)
        done = np.zeros(n, bool)
        for k in range(k0, k1 + 1):
            ths = t_hs0 + k * T
            xa = x_hs0 + k * 2.0 * step
            a_flat = np.array([xa, y_side, heel_h])
            t_flat = a_flat + lm * (np.cos(phi0) * fwd - np.sin(phi0) * up)
            # heel strike -> foot flat: roll about the fixed ankle point
            m = (t >= ths) & (t < ths + FF * T) & ~done
            if m.any():
                phi = _hermite([(ths, phi_hs, omega_hs), (ths + FF * T, phi0, 0.0)], t[m])
                ankle[m] = a_flat
                toe[m] = _foot_toe(np.tile(a_flat, (m.sum(), 1)), phi, fwd, lm)
                done |= m
            # foot flat
            m = (t >= ths + FF * T) & (t < ths + HO * T) & ~done
            ankle[m], toe[m] = a_flat, t_flat
            done |= m
            # heel-off -> toe-off: roll about the fixed ball of the foot
            m = (t >= ths + HO * T) & (t <= ths + TO * T) & ~done
            if m.any():
                phi = _hermite([(ths + HO * T, phi0, 0.0), (ths + TO * T, phi_to, omega_to)], t[m])
                toe[m] = t_flat
                ankle[m] = _foot_ankle(np.tile(t_flat, (m.sum(), 1)), phi, fwd, lm)
                done |= m
            c_ankle |= _mask(t, [(ths, ths + HO * T)])
            c_toe |= _mask(t, [(ths + FF * T, ths + TO * T)])
            # swing to the next heel strike
            t0s, t1s = ths + TO * T, ths + T
            m = (t > t0s) & (t < t1s) & ~done
            if m.any():
                a0 = _foot_ankle(t_flat[None], np.array([phi_to]), fwd, lm)[0]
                # ankle velocity at toe-off: rotation about the toe at omega_to
                v0 = lm * omega_to * (np.sin(phi_to) * fwd + np.cos(phi_to) * up)
                a1 = a_flat + 2.0 * step * fwd
                u = (t[m] - t0s) / (t1s - t0s)
                ax = _hermite([(t0s, a0[0], v0[0]), (t1s, a1[0], 0.0)], t[m])
                az = _hermite([(t0s, a0[2], v0[2]), (t1s, a1[2], 0.0)], t[m])
                az = az + 0.05 * sc * np.sin(np.pi * u) ** 2
                phi = _hermite([(t0s, phi_to, omega_to), (t1s, phi_hs, omega_hs)], t[m])
                ankle[m] = np.stack([ax, np.full(m.sum(), y_side), az], -1)
                toe[m] = _foot_toe(ankle[m], phi, fwd, lm)
                done |= m
        if not done.all():
            raise RuntimeError("procedural_walk: internal error, a frame has no foot phase")
        return ankle, toe, c_ankle, c_toe

    # left heel strike at t = 0 where the left ankle is d_hs ahead of the pelvis
    x_left0 = x_p[0] + d_hs
    feet = {"L": foot_track(0.0, x_left0, 1.0),
            "R": foot_track(-Ts, x_left0 - step, -1.0)}

    q = np.zeros((n, N_DOFS))
    q[:, 0] = x_p
    q[:, 1] = y_sway
    _set(q, "root.yaw", yaw)
    _set(q, "root.pitch", 0.05 + 0.015 * np.cos(2.0 * phase))
    _set(q, "root.roll", 0.03 * np.sin(phase))
    _set(q, "back.flex", 0.03 * np.ones(n))
    _set(q, "back.twist", -1.3 * (yaw - yaw0))
    _set(q, "neck.flex", -0.06 * np.ones(n))
    _set(q, "neck.twist", 0.3 * (yaw - yaw0))
    # arms swing opposite to the legs: at the left heel strike the right arm is forward
    swing = 0.32 * arm * np.cos(phase)
    _set(q, "humerus.R.flex", 0.05 + swing)
    _set(q, "humerus.L.flex", 0.05 - swing)
    _both(q, "humerus.*.abduct", 0.1 * np.ones(n))
    _set(q, "radius.R.flex", 0.35 + 0.2 * np.cos(phase))
    _set(q, "radius.L.flex", 0.35 - 0.2 * np.cos(phase))
    _both(q, "clavicle.*.elevate", 0.03 * np.ones(n))

    # pelvis height: nominal standing height minus a walking crouch, lowered
    # uniformly until both legs reach their feet with the knee flexed >= ~8 deg
    z_nom = heel_h + 0.97 * (lf + lt) + bob
    q[:, 2] = z_nom
    P_up = forward_kinematics(q, L)
    lmax = 0.996 * (lf + lt)
    lower = 0.0
    for side in ("L", "R"):
        hip = P_up[:, _P[f"hip.{side}"]]
        ankle = feet[side][0]
        dh = np.linalg.norm((hip - ankle)[:, :2], axis=-1)
        if np.any(dh >= lmax):
            raise ValueError("step_m: the step is too long for the legs; use a shorter step")
        allowed = np.sqrt(lmax ** 2 - dh ** 2)
        lower = max(lower, float(np.max((hip[:, 2] - ankle[:, 2]) - allowed)))
    q[:, 2] -= lower
    P_up = forward_kinematics(q, L)

    legs = {}
    contacts = {}
    for side in ("L", "R"):
        ankle, toe, c_ankle, c_toe = feet[side]
        hip = P_up[:, _P[f"hip.{side}"]]
        legs[f"knee.{side}"] = _leg(hip, ankle, fwd, lf, lt)
        legs[f"ankle.{side}"] = ankle
        legs[f"toe.{side}"] = toe
        contacts[f"ankle.{side}"] = c_ankle
        contacts[f"toe.{side}"] = c_toe
    q, P = _assemble(q, L, legs)
    strikes = {"L": [k * T for k in range(steps + 1) if k * T <= t_end],
               "R": [Ts + k * T for k in range(steps + 1) if Ts + k * T <= t_end]}
    meta = {"heel_strikes_s": strikes, "step_m": step, "speed_mps": speed, "stride_s": T,
            "pelvis_lowered_m": lower, "generator": "procedural_walk", "seed": seed}
    return Motion("walk", float(fps), P, q, L, sole, contacts, float(mass_kg), float(height_m), 1, meta)
