"""How much of the body weight the solved contact forces carry, for the diagnostics.

Segments solved apart meet at the keyframes in position: each may end with its own
velocity there.  Where the keyframes fall inside stance phases (a run, one keyframe in
every stance), both segments can let the body sink towards the keyframe with little
support, and the velocity jump at the keyframe stands in for the push: measured on the
Rajagopal run (``benchmarks/grf_opensim.py --trial run``), the forces carried 64 % of
the body weight over the clip where the motion's centre of mass needs 97-98 %, and the
vertical GRF missed the force plates by 160 % body weight (docs/design/interpolation.md,
"The weight the forces carry").  Every other benchmark motion is within 3.5 % (table 1,
true and estimated key poses; the OpenSim walk).  The pipeline solves such a clip again
with the velocity continuous at the keyframes (``Settings.continuity`` "auto",
``pipeline._velocity_continuity``) and warns when the two still differ by more than
``WEIGHT_BALANCE_TOL``.
"""

import numpy as np

__all__ = ["weight_balance", "balance_diagnostics", "WEIGHT_BALANCE_TOL"]

# fraction of the body weight: every benchmark motion but the run is within 0.035
WEIGHT_BALANCE_TOL = 0.10


def weight_balance(vertical_bw, com_z, dt, g):
    """The body weight the contact forces carry, and what the motion needs, over a clip.

    By Newton over the interior frames ``1 .. F-2``, with the centre of mass'
    acceleration taken as its second difference, ``mean(F_z / m g)`` must equal
    ``1 + (v_end - v_start) / (g T)``; the forces of a motion that jumps in velocity
    where nothing pushes do not.

    Parameters
    ----------
    vertical_bw : ndarray, shape (F,)
        Total vertical contact force per frame (every contact), in body weights.
    com_z : ndarray, shape (F,)
        Height of the whole-body centre of mass per frame (m).
    dt : float
        Frame interval (s).
    g : float
        Gravity (m/s^2).

    Returns
    -------
    carried : float
        Mean vertical contact force over the interior frames (body weights).
    needed : float
        What the centre of mass' motion needs over the same frames (body weights).
    unexplained : ndarray, shape (F,)
        Per frame, the centre of mass' vertical acceleration as a force, less the
        contact force (body weights; 0 at the first and last frame): where the
        velocity jumps, one frame carries it.

    Raises
    ------
    ValueError
        Fewer than 3 frames, shapes that differ, or ``dt`` / ``g`` not > 0.
    """
    v = np.asarray(vertical_bw, float)
    c = np.asarray(com_z, float)
    if v.ndim != 1 or c.shape != v.shape:
        raise ValueError(f"vertical_bw, com_z: expected two arrays of shape (F,), got {v.shape} and {c.shape}")
    if len(v) < 3:
        raise ValueError(f"vertical_bw: expected at least 3 frames, got {len(v)}")
    if not (dt > 0 and g > 0):
        raise ValueError(f"dt, g: expected both > 0, got {dt} and {g}")
    accel_bw = 1.0 + (c[2:] - 2.0 * c[1:-1] + c[:-2]) / (dt * dt * g)
    unexplained = np.zeros_like(v)
    unexplained[1:-1] = accel_bw - v[1:-1]
    return float(np.mean(v[1:-1])), float(np.mean(accel_bw)), unexplained


def balance_diagnostics(frames, q, lengths, params, mass_kg, dt, key_frames, contacts, g):
    """The result's ``contact_force_weight_*`` diagnostics of a solved clip.

    Parameters
    ----------
    frames : ndarray of int, shape (F,)
    q : ndarray, shape (F, 37)
        The motion (``skeleton.DOF_NAMES`` order).
    lengths : ndarray, shape (17,)
    params : the body parameters of ``solvers.dynamics`` for ``lengths``
    mass_kg, dt, g : float
    key_frames : sequence of int
        The clip's keyframes (the interior ones are where segments meet).
    contacts : list of formats.ContactForce
        Every contact's force (N, world frame).

    Returns
    -------
    dict
        ``contact_force_weight_carried`` and ``contact_force_weight_needed`` (body
        weights, None under 3 frames) and ``contact_force_weight_unexplained_keyframes``
        (the interior keyframes where most of the difference falls, largest first, at
        most 3).
    """
    from .. import dynamics
    frames = np.asarray(frames)
    out = {"contact_force_weight_carried": None, "contact_force_weight_needed": None,
           "contact_force_weight_unexplained_keyframes": []}
    if len(frames) < 3:
        return out
    vertical = np.zeros(len(frames))
    for cf in contacts:
        vertical[np.searchsorted(frames, cf.frames)] += np.asarray(cf.force)[:, 2]
    com_z = dynamics.com_position(np.asarray(q, float), lengths, params)[:, 2]
    carried, needed, unexplained = weight_balance(vertical / (mass_kg * g), com_z, dt, g)
    row = {int(f): i for i, f in enumerate(frames)}
    keys = [int(f) for f in list(key_frames)[1:-1] if int(f) in row]
    keys.sort(key=lambda f: -abs(unexplained[row[f]]))
    out.update(contact_force_weight_carried=round(carried, 4), contact_force_weight_needed=round(needed, 4),
               contact_force_weight_unexplained_keyframes=keys[:3])
    return out
