"""Straight scene edges seen by a camera: what a user marks for Focal Length from Lines.

:func:`wall_edges` puts two walls at right angles behind the actor and returns
the image lines of their horizontal edges (floor line, window top, shelf),
for the benchmark (``benchmarks/keyframes.py --lines``) and the tests of
``solvers.keyframes.vanishing`` and the add-on.
"""

import numpy as np

from .projection import project_camera_points

__all__ = ["wall_edges"]


def wall_edges(motion, camera, n_lines=2, angle_deg=30.0, back_m=2.0, top_m=1.8, length_m=3.0,
               frame=0):
    """Horizontal edges of two walls behind the actor, as pixels of ``camera``.

    The walls stand ``back_m`` beyond the actor's mean pelvis position, on the
    side away from the camera, along the directions at ``angle_deg`` and
    ``angle_deg + 90`` degrees to the camera's horizontal view.  Each carries
    ``n_lines`` edges evenly spaced in height from its floor line up to
    ``top_m``, ``length_m`` long; they are shortened, and the lowest raised,
    until every endpoint is inside the image.

    Parameters
    ----------
    motion : Motion
    camera : CameraTrack
    n_lines : int
        Edges per wall (>= 2).
    frame : int
        Index of the camera pose to use (a static camera has one).

    Returns
    -------
    (ndarray, ndarray)
        Edges of direction A and of direction B, each (n_lines, 2, 2) pixels
        (origin top left), noise-free.

    Raises
    ------
    ValueError
        When no such edges fit in the image.
    """
    if int(n_lines) < 2:
        raise ValueError(f"n_lines: a direction needs at least 2 edges, got {n_lines!r}")
    R, t = camera.R[frame], camera.t[frame]
    f = camera.focal_px[frame:frame + 1]
    fwd = R[2, :2] / np.linalg.norm(R[2, :2])
    a = np.deg2rad(angle_deg)
    u = np.array([fwd[0] * np.cos(a) - fwd[1] * np.sin(a), fwd[0] * np.sin(a) + fwd[1] * np.cos(a)])
    v = np.array([-u[1], u[0]])
    centre = motion.points[:, 0, :2].mean(axis=0)
    size = np.array([camera.width, camera.height])
    # shorter edges first, then a raised lowest one
    tries = [(low, half) for low in np.arange(0.0, 0.9, 0.1) for half in 0.5 * length_m * 0.85 ** np.arange(8)]
    out = []
    for d1, d2 in ((u, v), (v, u)):
        base = centre + (back_m if d2 @ fwd > 0 else -back_m) * d2
        for low, half in tries:
            heights = np.linspace(low, top_m, int(n_lines))
            P = np.array([[np.r_[base - half * d1, z], np.r_[base + half * d1, z]] for z in heights])
            uv = project_camera_points((P @ R.T + t)[None], f, camera.principal_px)[0]
            if np.all((uv > 0) & (uv < size)):
                out.append(uv)
                break
        else:
            raise ValueError("wall_edges: no wall edges behind the actor fit in the image; "
                             "give a smaller back_m or top_m")
    return out[0], out[1]
