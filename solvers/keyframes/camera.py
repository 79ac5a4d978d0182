"""Pinhole cameras at the keyframes: known, or static with an unknown pose.

A static camera of unknown pose is parametrised in a world frame chosen so
that gravity is ``-z``, the ground is ``z = 0``, the camera centre is at
``(0, 0, h)`` and the camera looks along ``+y`` when level: its world-to-camera
rotation is ``R = Rz(roll) @ Rx(tilt) @ R_LEVEL`` (rotations about the camera's
own axes), so three numbers (tilt, roll, h) describe it.  The focal length,
when unknown, is a fourth parameter, as its logarithm.
"""

import numpy as np

__all__ = ["R_LEVEL", "static_rotation", "CameraModel"]

# camera x = world x, camera y (down) = -world z, camera z (forward) = world y
R_LEVEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _drx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[0.0, 0.0, 0.0], [0.0, -s, -c], [0.0, c, -s]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _drz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


def _read_only(a):
    v = np.asarray(a).view()
    v.flags.writeable = False
    return v


def static_rotation(tilt, roll):
    """World-to-camera rotation of the unknown static camera (positive tilt looks down)."""
    return _rz(roll) @ _rx(tilt) @ R_LEVEL


def pose_parameters(R, C):
    """Inverse of :func:`static_rotation`: (tilt, roll, h) of a rotation and centre.

    The yaw about world z is not representable and must already be zero
    (the camera's forward axis in the world's y-z plane).
    """
    M = R @ R_LEVEL.T          # = Rz(roll) Rx(tilt)
    roll = np.arctan2(M[1, 0], M[0, 0])
    tilt = np.arctan2(M[2, 1], M[2, 2])
    return float(tilt), float(roll), float(C[2])


class CameraModel:
    """The cameras of the K keyframes and their free parameters.

    Parameters
    ----------
    K : int
    R, t : ndarray (K, 3, 3), (K, 3) or None
        Known world-to-camera poses; None for the unknown static camera.
    focal : ndarray (K,) or None
        Known focal lengths; None: one unknown focal length.
    principal : ndarray (2,)

    Attributes
    ----------
    n_params : int
        Free parameters, in the order ``[log f] + [tilt, roll, h]``.
    """

    def __init__(self, K, R, t, focal, principal):
        self.K = K
        self.R_known = None if R is None else np.asarray(R, float)
        self.t_known = None if t is None else np.asarray(t, float)
        self.focal_known = None if focal is None else np.asarray(focal, float)
        self.principal = np.asarray(principal, float)
        self.free_focal = focal is None
        self.free_pose = R is None
        self.n_params = int(self.free_focal) + 3 * int(self.free_pose)
        self._last = (None, None)     # (theta bytes, evaluate's result)

    @property
    def focal_slot(self):
        """Index of log f in the camera parameters, or None."""
        return 0 if self.free_focal else None

    @property
    def pose_slots(self):
        """Indices of (tilt, roll, h) in the camera parameters, or None."""
        if not self.free_pose:
            return None
        s = int(self.free_focal)
        return (s, s + 1, s + 2)

    def evaluate(self, theta):
        """Cameras and their derivatives for the parameters ``theta``.

        Returns
        -------
        R : ndarray (K, 3, 3)
        t : ndarray (K, 3)
        f : ndarray (K,)
        dR : ndarray (n_params, 3, 3)
            Derivative of the (static) rotation; zero for known poses.
        dt : ndarray (n_params, 3)
        df : ndarray (n_params,)
            Derivative of f (static focal).

        The arrays are read-only: the last result is reused while ``theta``
        does not change (the solver evaluates the same cameras for a cost and
        then for its normal equations).
        """
        theta = np.asarray(theta, float)
        key = theta.tobytes()
        if self._last[0] == key:
            return self._last[1]
        out = tuple(_read_only(a) for a in self._evaluate(theta))
        self._last = (key, out)
        return out

    def _evaluate(self, theta):
        n = self.n_params
        dR = np.zeros((n, 3, 3))
        dt = np.zeros((n, 3))
        df = np.zeros(n)
        if self.free_focal:
            f0 = float(np.exp(theta[0]))
            f = np.full(self.K, f0)
            df[0] = f0
        else:
            f = self.focal_known
        if self.free_pose:
            i = self.pose_slots[0]
            tilt, roll, h = theta[i:i + 3]
            Rs = static_rotation(tilt, roll)
            C = np.array([0.0, 0.0, h])
            dR[i] = _rz(roll) @ _drx(tilt) @ R_LEVEL
            dR[i + 1] = _drz(roll) @ _rx(tilt) @ R_LEVEL
            dt[i] = -dR[i] @ C
            dt[i + 1] = -dR[i + 1] @ C
            dt[i + 2] = -Rs[:, 2]
            R = np.broadcast_to(Rs, (self.K, 3, 3))
            t = np.broadcast_to(-Rs @ C, (self.K, 3))
        else:
            R, t = self.R_known, self.t_known
        return R, t, f, dR, dt, df
