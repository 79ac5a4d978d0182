"""OpenSim trials as :class:`~.motions.Motion`: markers, force plates, inverse dynamics.

Readers of OpenSim's text files and two loaders for the physics benchmark
(``benchmarks/grf_opensim.py``, issue 5 table 2):

- :func:`load_opensim_trc` - marker trajectories (``.trc``; mm or m, Y up)
  in the Z-up world, metres;
- :func:`load_grf_mot` - force plates (``.mot``/``.sto``: force N, centre of
  pressure m, free torque N m, ground frame), each assigned to a foot by the
  ExternalLoads ``.xml`` that goes with it;
- :func:`load_id_sto` - OpenSim's inverse-dynamics generalized forces;
- :func:`load_gait2354_walk`, :func:`load_rajagopal_run` - the two trials of
  ``shared/evaldata/opensim`` as Motions of our 18 points, with the plates'
  forces per foot and OpenSim's joint moments (where present) resampled to
  the motion's frames in ``meta["reference"]`` (an :class:`OpenSimReference`).

Both trials were recorded on split-belt instrumented treadmills (the pelvis
stays within a few centimetres while the feet move backwards at the belt
speed in stance).  A belt at constant speed is an inertial frame, so the
loaders express the motion in the belt's frame (``x_lab - v_belt (t - t0)``):
an overground motion with stationary stance feet and exactly the same forces,
which is what the solvers' stationary ground contacts describe.

How each of the 18 points is made from the markers, and what was measured
about it, is in ``docs/design/opensim-benchmark.md``.  Nothing here imports
``bpy``; the data stay outside the repository.
"""

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace

import numpy as np

from .. import names
from ..filters import lowpass
from .evaldata import y_up_to_z_up

__all__ = [
    "OpenSimFormatError", "MarkerData", "PlateData", "GroundReactions", "JointMoments",
    "OpenSimReference", "load_opensim_trc", "load_grf_mot", "load_id_sto", "read_external_loads",
    "load_gait2354_walk", "load_rajagopal_run", "subclip", "model_motion", "oracle_ground_reaction",
    "oracle_joint_torques", "harrington_hip_centres", "functional_joint", "rigid_fit", "id_coordinates_lowpass",
    "MOMENT_MAPS", "CONTACT_THRESHOLD_N",
]

_P = names.POINT_INDEX
# a foot is on the ground while its plate's vertical force exceeds this (N)
CONTACT_THRESHOLD_N = 20.0
_MM = {"mm": 1e-3, "m": 1.0, "cm": 1e-2, "meters": 1.0, "millimeters": 1e-3}


class OpenSimFormatError(ValueError):
    """An OpenSim file cannot be read or lacks what the loader needs."""


# ---------------------------------------------------------------------------
# containers

@dataclass(eq=False)
class MarkerData:
    """Marker trajectories of a ``.trc`` file in the Z-up world.

    Attributes
    ----------
    names : tuple of str
        Marker labels in file order.
    times : ndarray, shape (F,)
        Time of each frame (s), the file's own clock.
    rate_hz : float
        ``DataRate`` of the header.
    positions : ndarray, shape (F, M, 3)
        Metres, right-handed, Z up (the file's ``(X, Y, Z)`` Y-up becomes
        ``(X, -Z, Y)``); NaN where a marker is missing.
    source : str
    """

    names: tuple
    times: np.ndarray
    rate_hz: float
    positions: np.ndarray
    source: str = ""

    def __getitem__(self, name):
        """Trajectory (F, 3) of marker ``name``."""
        try:
            return self.positions[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{self.source or 'trc'}: no marker {name!r}; markers: "
                           f"{', '.join(self.names)}") from None

    def has(self, *labels):
        """True when every marker of ``labels`` is present."""
        return all(n in self.names for n in labels)


@dataclass(eq=False)
class PlateData:
    """One force plate's data, ground frame (Z up).

    Attributes
    ----------
    force : ndarray, shape (T, 3)
        Force the plate exerts on the foot (N).
    cop : ndarray, shape (T, 3)
        Centre of pressure (m); NaN where the vertical force is below
        :data:`CONTACT_THRESHOLD_N` (undefined).
    free_torque : ndarray, shape (T, 3)
        Free moment about the centre of pressure (N m).
    identifiers : tuple of str
        The ``force``, ``point`` and ``torque`` column prefixes read.
    """

    force: np.ndarray
    cop: np.ndarray
    free_torque: np.ndarray
    identifiers: tuple = ()

    def moment_about_origin(self):
        """``cop x force + free_torque`` (T, 3) N m, zero where unloaded."""
        c = np.nan_to_num(self.cop)
        return np.cross(c, self.force) + self.free_torque


@dataclass(eq=False)
class GroundReactions:
    """Force plates of a ``.mot`` file, one per foot.

    Attributes
    ----------
    times : ndarray, shape (T,)
    rate_hz : float
    plates : dict
        ``{"L": PlateData, "R": PlateData}``.
    ground_height_m : float
        Height of the plates' surface (the centre of pressure's height), Z up.
    source : str
    """

    times: np.ndarray
    rate_hz: float
    plates: dict
    ground_height_m: float = 0.0
    source: str = ""


@dataclass(eq=False)
class JointMoments:
    """Generalized forces of an OpenSim inverse-dynamics ``.sto``.

    Attributes
    ----------
    times : ndarray, shape (T,)
    names : tuple of str
        Column labels (``hip_flexion_r_moment``, ``pelvis_tx_force``...).
    values : ndarray, shape (T, K)
        N m for rotational coordinates, N for translational ones.
    source : str
    """

    times: np.ndarray
    names: tuple
    values: np.ndarray
    source: str = ""

    def __getitem__(self, name):
        """Column ``name`` (T,)."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{self.source or 'sto'}: no column {name!r}; columns: "
                           f"{', '.join(self.names)}") from None


@dataclass(eq=False)
class OpenSimReference:
    """Measured forces and moments of a trial, on the motion's frames.

    Attributes
    ----------
    times_s : ndarray, shape (F,)
        Time of each frame on the recording's clock (s).
    grf : dict
        ``{"L": {"force": (F, 3), "cop": (F, 3), "free_torque": (F, 3)}, "R": ...}``:
        each foot's plate in the motion's world (the belt frame, Z up, ground
        at z = 0), N, m and N m; ``cop`` is NaN while the foot is unloaded.
        Low-pass filtered at ``grf_lowpass_hz`` before sampling.
    moments : dict of str to ndarray (F,)
        OpenSim's joint moments mapped onto our dof names
        (``femur.L.flex``, ``tibia.L.flex``, ``metatarsal.L.dorsiflex``, both
        sides) with our sign conventions (N m); NaN outside the time range of
        the inverse-dynamics file.  Empty when the trial has none.
    moment_sources : dict of str to (str, float)
        dof name -> (OpenSim column, sign) used for ``moments``.
    mass_kg : float
    grf_lowpass_hz : float
    belt_velocity : ndarray, shape (3,)
        Belt velocity in the laboratory (m/s, Z-up world, horizontal).
    frame_shift : ndarray, shape (F, 3)
        What was added to laboratory positions at each frame to give the
        motion's world (m): ``-belt_velocity * (t - t_0)`` horizontally (the
        belt frame) and ``-ground height`` vertically.
    """

    times_s: np.ndarray
    grf: dict
    moments: dict
    moment_sources: dict
    mass_kg: float
    grf_lowpass_hz: float
    belt_velocity: np.ndarray
    frame_shift: np.ndarray

    @property
    def body_weight_n(self):
        """``mass_kg * 9.81`` (N)."""
        return self.mass_kg * 9.81

    def total_force(self):
        """Sum of both plates' forces (F, 3) N."""
        return self.grf["L"]["force"] + self.grf["R"]["force"]

    def subset(self, index):
        """The reference at ``index`` (a slice or index array of frames)."""
        return replace(
            self, times_s=self.times_s[index],
            grf={s: {k: v[index].copy() for k, v in d.items()} for s, d in self.grf.items()},
            moments={k: v[index].copy() for k, v in self.moments.items()},
            frame_shift=self.frame_shift[index].copy())


# ---------------------------------------------------------------------------
# readers

def _read_lines(path):
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            return f.read().splitlines()
    except OSError as e:
        raise OpenSimFormatError(f"{path}: cannot read the file ({e.strerror or e})") from None


def load_opensim_trc(path):
    """Read a ``.trc`` marker file (OpenSim/Motion Analysis, tab-separated).

    Parameters
    ----------
    path : str
        Header lines ``PathFileType``, the ``DataRate ... Units ...`` names
        and values, the marker labels (``Frame#  Time  name  ...``), the
        ``X1 Y1 Z1 ...`` line, then one row per frame; empty cells are
        missing markers.

    Returns
    -------
    MarkerData
        Metres (``Units`` mm, cm or m), Y-up data rotated to Z up.

    Raises
    ------
    OpenSimFormatError
        Naming the file and what is wrong.
    """
    lines = _read_lines(path)
    if len(lines) < 6 or not lines[0].startswith("PathFileType"):
        raise OpenSimFormatError(f"{path}: not a TRC file (first line must start with 'PathFileType')")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    header = {k.strip(): v.strip() for k, v in zip(keys, vals)}
    try:
        rate = float(header["DataRate"])
        n_markers = int(header["NumMarkers"])
    except (KeyError, ValueError):
        raise OpenSimFormatError(f"{path}: header line 3 lacks DataRate or NumMarkers") from None
    unit = header.get("Units", "mm").lower()
    if unit not in _MM:
        raise OpenSimFormatError(f"{path}: unknown Units {unit!r}; expected mm, cm or m")
    labels = [s.strip() for s in lines[3].split("\t")[2:]]
    labels = tuple(s for s in labels if s)
    if len(labels) != n_markers:
        raise OpenSimFormatError(f"{path}: NumMarkers is {n_markers} but line 4 names {len(labels)} markers")
    rows = []
    for k, line in enumerate(lines[5:], start=6):
        if not line.strip():
            continue
        cells = line.split("\t")
        if len(cells) < 2 + 3 * n_markers:
            cells = cells + [""] * (2 + 3 * n_markers - len(cells))
        try:
            rows.append([float(c) if c.strip() else np.nan for c in cells[:2 + 3 * n_markers]])
        except ValueError:
            raise OpenSimFormatError(f"{path}: line {k} has a value that is not a number") from None
    if len(rows) < 2:
        raise OpenSimFormatError(f"{path}: fewer than two frames of data")
    data = np.array(rows)
    times = data[:, 1]
    if not np.all(np.diff(times) > 0):
        raise OpenSimFormatError(f"{path}: the Time column is not strictly increasing")
    xyz = data[:, 2:].reshape(len(data), n_markers, 3) * _MM[unit]
    return MarkerData(labels, times, rate, y_up_to_z_up(xyz), os.path.abspath(path))


def _read_table(path):
    """Column labels and the numeric table of an OpenSim ``.mot``/``.sto``."""
    lines = _read_lines(path)
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None or end + 1 >= len(lines):
        raise OpenSimFormatError(f"{path}: no 'endheader' line followed by column labels; "
                                 "is this an OpenSim .mot/.sto file?")
    header = lines[:end]
    labels = tuple(lines[end + 1].split())
    rows = []
    for k, line in enumerate(lines[end + 2:], start=end + 3):
        if not line.strip():
            continue
        cells = line.split()
        if len(cells) != len(labels):
            raise OpenSimFormatError(f"{path}: line {k} has {len(cells)} values, the labels name {len(labels)}")
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            raise OpenSimFormatError(f"{path}: line {k} has a value that is not a number") from None
    if len(rows) < 2:
        raise OpenSimFormatError(f"{path}: fewer than two rows of data")
    data = np.array(rows)
    if labels[0].lower() != "time" or not np.all(np.diff(data[:, 0]) > 0):
        raise OpenSimFormatError(f"{path}: the first column must be a strictly increasing 'time'")
    in_degrees = any(re.fullmatch(r"\s*inDegrees\s*=\s*yes\s*", h, re.I) for h in header)
    return labels, data, in_degrees


def read_external_loads(path):
    """Which plate columns act on which foot, from an OpenSim ExternalLoads ``.xml``.

    Parameters
    ----------
    path : str

    Returns
    -------
    dict
        ``{"L": (force_id, point_id, torque_id), "R": (...)}``: the column
        prefixes of each foot's force (``..._vx``), centre of pressure
        (``..._px``) and torque (``..._x``); a foot is the side of the body the
        force is ``applied_to_body`` (``calcn_r``, ``foot_l``, ``toes_r``...).

    Raises
    ------
    OpenSimFormatError
        Unreadable XML, a force on a body of no known side, expressed in a
        body other than ground, or a foot named twice or not at all.
    """
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise OpenSimFormatError(f"{path}: cannot read the ExternalLoads XML ({e})") from None
    out = {}
    for ef in root.iter("ExternalForce"):
        def text(tag):
            el = ef.find(tag)
            return "" if el is None or el.text is None else el.text.strip()

        if text("isDisabled").lower() == "true":
            continue
        body = text("applied_to_body")
        side = "R" if re.search(r"_r$", body) else "L" if re.search(r"_l$", body) else None
        if side is None:
            raise OpenSimFormatError(f"{path}: ExternalForce {ef.get('name')!r} is applied to {body!r}, "
                                     "which is not a left (_l) or right (_r) body")
        for tag in ("force_expressed_in_body", "point_expressed_in_body"):
            if text(tag) not in ("", "ground"):
                raise OpenSimFormatError(f"{path}: ExternalForce {ef.get('name')!r}: {tag} is "
                                         f"{text(tag)!r}; only 'ground' is supported")
        if side in out:
            raise OpenSimFormatError(f"{path}: two ExternalForces act on the {side} foot")
        out[side] = (text("force_identifier"), text("point_identifier"), text("torque_identifier"))
    missing = {"L", "R"} - set(out)
    if missing:
        raise OpenSimFormatError(f"{path}: no ExternalForce on the {' and '.join(sorted(missing))} foot")
    return out


def _default_xml(path):
    stem = os.path.splitext(path)[0]
    for cand in (stem + ".xml", stem + "_grf.xml"):
        if os.path.exists(cand):
            return cand
    raise OpenSimFormatError(f"{path}: no ExternalLoads file {os.path.basename(stem)}.xml next to it; "
                             "pass external_loads= the .xml that maps the plates to the feet")


def load_grf_mot(path, external_loads=None):
    """Read force plates (``.mot``) and assign them to the feet.

    Parameters
    ----------
    path : str
        Columns ``time``, then per plate ``<id>vx vy vz`` (N), ``<id>px py pz``
        (m), ``<id>x y z`` torque (N m), in the Y-up ground frame.
    external_loads : str, optional
        The ExternalLoads ``.xml`` naming each foot's columns; default the
        ``.xml`` of the same name next to ``path``.

    Returns
    -------
    GroundReactions
        Z-up world; the centre of pressure is NaN while the plate's vertical
        force is below :data:`CONTACT_THRESHOLD_N`.

    Raises
    ------
    OpenSimFormatError
    """
    xml = external_loads if external_loads is not None else _default_xml(path)
    ids = read_external_loads(xml)
    labels, data, _ = _read_table(path)
    col = {n: i for i, n in enumerate(labels)}
    plates = {}
    heights = []
    for side, (fid, pid, tid) in ids.items():
        def block(prefix, what):
            keys = [prefix + a for a in ("x", "y", "z")]
            miss = [k for k in keys if k not in col]
            if miss:
                raise OpenSimFormatError(f"{path}: no column {miss[0]!r} for the {side} foot's {what} "
                                         f"(named in {os.path.basename(xml)})")
            return y_up_to_z_up(data[:, [col[k] for k in keys]])

        f = block(fid, "force")
        p = block(pid, "centre of pressure")
        tq = block(tid, "torque")
        loaded = f[:, 2] > CONTACT_THRESHOLD_N
        if loaded.any():
            heights.append(np.median(p[loaded, 2]))
        p = np.where(loaded[:, None], p, np.nan)
        plates[side] = PlateData(f, p, tq, (fid, pid, tid))
    t = data[:, 0]
    # the times are rounded in the file (0.0017 s steps at 600 Hz): average over the file
    rate = float(np.round((len(t) - 1) / (t[-1] - t[0]), 3))
    return GroundReactions(t, rate, plates, float(np.mean(heights)) if heights else 0.0,
                           os.path.abspath(path))


def load_id_sto(path):
    """Read OpenSim's inverse-dynamics generalized forces (``inverse_dynamics.sto``).

    Parameters
    ----------
    path : str
        Columns ``time`` and ``<coordinate>_moment`` (N m) /
        ``<coordinate>_force`` (N).

    Returns
    -------
    JointMoments

    Raises
    ------
    OpenSimFormatError
    """
    labels, data, in_degrees = _read_table(path)
    if in_degrees:
        raise OpenSimFormatError(f"{path}: header says inDegrees=yes; generalized forces must be "
                                 "in N m and N (inDegrees=no)")
    return JointMoments(data[:, 0], labels[1:], data[:, 1:], os.path.abspath(path))


# ---------------------------------------------------------------------------
# geometry: filtering, rigid clusters, joint centres

def _unit(v):
    v = np.asarray(v, float)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def id_coordinates_lowpass(setup_path):
    """The low-pass cut-off (Hz) an OpenSim inverse-dynamics setup file applies to its
    coordinates before differentiating them (``lowpass_cutoff_frequency_for_coordinates``),
    or None: the file is absent, or it does not filter (a negative value)."""
    try:
        with open(setup_path, "r", encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError:
        return None
    m = re.search(r"<lowpass_cutoff_frequency_for_coordinates>\s*([-+0-9.eE]+)\s*<", text)
    if m is None:
        return None
    hz = float(m.group(1))
    return hz if hz > 0 else None


def rigid_fit(reference, points):
    """Least-squares rigid motion of a marker cluster (Söderkvist and Wedin 1993).

    Parameters
    ----------
    reference : ndarray, shape (M, 3)
        The cluster in its own frame (M >= 3, not collinear).
    points : ndarray, shape (F, M, 3)
        Its markers at each frame.

    Returns
    -------
    R : ndarray, shape (F, 3, 3)
    t : ndarray, shape (F, 3)
        ``points ~ R @ reference + t``.
    """
    ref = np.asarray(reference, float)
    X = np.asarray(points, float)
    rc = ref.mean(axis=0)
    xc = X.mean(axis=1)
    H = np.einsum("mi,fmj->fij", ref - rc, X - xc[:, None])
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, 1, 2), np.swapaxes(U, 1, 2)
    D = np.tile(np.eye(3), (len(X), 1, 1))
    D[:, 2, 2] = np.sign(np.linalg.det(V @ Ut))
    R = V @ D @ Ut
    return R, xc - np.einsum("fij,j->fi", R, rc)


def _cluster_shape(points, iterations=3):
    """A cluster's shape in its own frame from its trajectories (median over frames)."""
    X = np.asarray(points, float)
    ref = X[0] - X[0].mean(axis=0)
    for _ in range(iterations):
        R, t = rigid_fit(ref, X)
        ref = np.median(np.einsum("fji,fmj->fmi", R, X - t[:, None]), axis=0)
    return ref


def _to_local(R, t, p):
    """World points (F, 3) in a moving frame (F, 3)."""
    return np.einsum("fji,fj->fi", R, p - t)


def _to_world(R, t, c):
    """A point fixed in a moving frame (3,) in the world (F, 3)."""
    return np.einsum("fij,j->fi", R, c) + t


def harrington_hip_centres(r_asis, l_asis, sacrum):
    """Hip joint centres from the pelvis markers (Harrington et al. 2007).

    The regression without leg length: in the pelvis frame (origin mid-ASIS,
    z from left to right ASIS, x anterior in the plane of the ASISs and the
    sacrum, y up), ``x = -0.24 PD - 9.9``, ``y = -0.30 PW - 10.9``,
    ``z = +-(0.33 PW + 7.3)`` mm, with PW the inter-ASIS distance and PD the
    distance from the ASIS midpoint to the sacrum (mid-PSIS) marker.

    Parameters
    ----------
    r_asis, l_asis, sacrum : ndarray, shape (F, 3)
        Metres.

    Returns
    -------
    dict
        ``{"R": (F, 3), "L": (F, 3)}`` (m).
    """
    mid = 0.5 * (r_asis + l_asis)
    z = _unit(r_asis - l_asis)
    x = mid - sacrum
    x = _unit(x - np.sum(x * z, -1, keepdims=True) * z)
    y = np.cross(z, x)
    pw = np.linalg.norm(r_asis - l_asis, axis=-1)[..., None] * 1e3
    pd = np.linalg.norm(mid - sacrum, axis=-1)[..., None] * 1e3
    out = {}
    for side, sign in (("R", 1.0), ("L", -1.0)):
        out[side] = mid + ((-0.24 * pd - 9.9) * x + (-0.30 * pw - 10.9) * y
                           + sign * (0.33 * pw + 7.3) * z) * 1e-3
    return out


# the glenohumeral centre lies this fraction of the biacromial distance below
# the acromion marker (Rab, Petuskey and Bagley 2002)
_RAB_SHOULDER_DROP = 0.17


def _shoulder_centres(r_acr, l_acr, pelvis):
    """Glenohumeral centres below the acromion markers along the trunk's up axis."""
    lateral = _unit(l_acr - r_acr)
    up = 0.5 * (r_acr + l_acr) - pelvis
    up = _unit(up - np.sum(up * lateral, -1, keepdims=True) * lateral)
    drop = _RAB_SHOULDER_DROP * np.linalg.norm(l_acr - r_acr, axis=-1, keepdims=True)
    return {"R": r_acr - drop * up, "L": l_acr - drop * up}, up


def functional_joint(R1, t1, R2, t2):
    """Joint centre and axis between two moving clusters (SCoRE and SARA, Ehrig et al. 2006/2007).

    Minimises ``sum_f |R1 c1 + t1 - R2 c2 - t2|^2`` over ``c1``, ``c2``; for
    a hinge-like joint the problem is singular along the axis, whose
    direction in each frame is the least singular vector (SARA).

    Returns
    -------
    c1, c2 : ndarray, shape (3,)
        The minimum-norm solution in each cluster's frame (m).
    n1, n2 : ndarray, shape (3,)
        The singular direction (moving ``c1, c2`` by ``s * (n1, n2)`` keeps
        the fit); ``|n1|^2 + |n2|^2 = 1``.
    singular_values : ndarray, shape (6,)
    """
    F = len(R1)
    A = np.concatenate([R1, -R2], axis=2).reshape(3 * F, 6)
    b = (t2 - t1).reshape(-1)
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    x = Vt[:-1].T @ ((U[:, :-1].T @ b) / S[:-1])
    return x[:3], x[3:], Vt[-1, :3], Vt[-1, 3:], S


def _closest_on_axis_to_point(c, n, p):
    """Parameter s such that c + s n is nearest to p."""
    return float(np.dot(p - c, n) / np.dot(n, n))


def _closest_on_axis_to_line(c, n, a, u):
    """Parameter s such that c + s n is nearest to the line a + r u."""
    M = np.array([[n @ n, -(n @ u)], [n @ u, -(u @ u)]])
    rhs = -np.array([(c - a) @ n, (c - a) @ u])
    s, _ = np.linalg.solve(M, rhs)
    return float(s)


def _project_on_line(p, a, b):
    """Point of the line a-b nearest to p (all (F, 3))."""
    u = _unit(b - a)
    return a + np.sum((p - a) * u, -1, keepdims=True) * u


# ---------------------------------------------------------------------------
# the 18 points of each trial (laboratory frame, filtered markers)

def _mid(W, a, b):
    return 0.5 * (W[a] + W[b])


def _stack(W, labels):
    return np.stack([W[m] for m in labels], axis=1)


def _gait2354_points(W, S, height_m, floor_z):
    """Our 18 points from the Gait2354 walking markers, calibrated on the static trial.

    Parameters
    ----------
    W : dict of str to ndarray (F, 3)
        Filtered walking markers (m, Z up).
    S : dict of str to ndarray (3,)
        Static-trial markers (median over its frames), including the knee
        and ankle lateral/medial markers the walking trial lacks.
    height_m : float
        Stated standing height (sets the top of the head).
    floor_z : float
        Floor height of the static trial (m).

    Returns
    -------
    points : ndarray, shape (F, 18, 3)
    info : dict
        Per-cluster rigid-fit residuals (mm) and what was calibrated.
    """
    from ..skeleton.definition import DEFAULT_BONE_LENGTHS_M, REFERENCE_HEIGHT_M

    F = len(W["R.ASIS"])
    P = np.zeros((F, len(names.POINTS), 3))
    info = {"cluster_rms_mm": {}}

    def fit(labels, what):
        ref = np.array([S[m] for m in labels])
        X = _stack(W, labels)
        R, t = rigid_fit(ref, X)
        res = np.linalg.norm(np.einsum("fij,mj->fmi", R, ref) + t[:, None] - X, axis=-1)
        info["cluster_rms_mm"][what] = float(1e3 * np.sqrt(np.mean(res ** 2)))
        return R, t

    hips = harrington_hip_centres(W["R.ASIS"], W["L.ASIS"], W["V.Sacral"])
    hips_s = harrington_hip_centres(S["R.ASIS"], S["L.ASIS"], S["V.Sacral"])
    for side, x in (("R", "R"), ("L", "L")):
        P[:, _P[f"hip.{x}"]] = hips[side]
        knee_s = 0.5 * (S[f"{side}.Knee.Lat"] + S[f"{side}.Knee.Med"])
        ankle_s = 0.5 * (S[f"{side}.Ankle.Lat"] + S[f"{side}.Ankle.Med"])
        RT, tT = fit([f"{side}.Thigh.Upper", f"{side}.Thigh.Front", f"{side}.Thigh.Rear"], f"thigh.{x}")
        RS, tS = fit([f"{side}.Shank.Upper", f"{side}.Shank.Front", f"{side}.Shank.Rear"], f"shank.{x}")
        RF, tF = fit([f"{side}.Heel", f"{side}.Midfoot.Sup", f"{side}.Midfoot.Lat"], f"rearfoot.{x}")
        # the epicondyles' midpoint is carried by both thigh and shank markers
        # (their soft-tissue artefacts differ); the malleoli's by the shank and the rearfoot
        P[:, _P[f"knee.{x}"]] = 0.5 * (_to_world(RT, tT, knee_s) + _to_world(RS, tS, knee_s))
        P[:, _P[f"ankle.{x}"]] = 0.5 * (_to_world(RS, tS, ankle_s) + _to_world(RF, tF, ankle_s))
        P[:, _P[f"toe.{x}"]] = _mid(W, f"{side}.Toe.Lat", f"{side}.Toe.Med")
        P[:, _P[f"wrist.{x}"]] = _mid(W, f"{side}.Wrist.Lat", f"{side}.Wrist.Med")
    pelvis = 0.5 * (hips["R"] + hips["L"])
    pelvis_s = 0.5 * (hips_s["R"] + hips_s["L"])
    P[:, _P["pelvis"]] = pelvis
    gh, _ = _shoulder_centres(W["R.Acromium"], W["L.Acromium"], pelvis)
    gh_s, _ = _shoulder_centres(S["R.Acromium"], S["L.Acromium"], pelvis_s)
    for side in ("R", "L"):
        P[:, _P[f"shoulder.{side}"]] = gh[side]
        # static T-pose with straight arms: the elbow centre is the point of
        # the shoulder-wrist line nearest the lateral elbow marker; the
        # upper arm (shoulder centre, biceps and elbow markers) carries it
        wrist_s = 0.5 * (S[f"{side}.Wrist.Lat"] + S[f"{side}.Wrist.Med"])
        elbow_s = _project_on_line(S[f"{side}.Elbow"], gh_s[side], wrist_s)
        ref = np.array([gh_s[side], S[f"{side}.Bicep"], S[f"{side}.Elbow"]])
        X = np.stack([gh[side], W[f"{side}.Bicep"], W[f"{side}.Elbow"]], axis=1)
        R, t = rigid_fit(ref, X)
        P[:, _P[f"elbow.{side}"]] = _to_world(R, t, elbow_s)
    P[:, _P["thorax"]] = 0.5 * (gh["R"] + gh["L"])
    # standing upright in the static trial, the top of the head is at the
    # stated height under the Top.Head marker and the base of the skull one
    # head-bone length below it; the three head markers carry both
    head_labels = ["R.Temple", "L.Temple", "Top.Head"]
    top_s = S["Top.Head"].copy()
    top_s[2] = floor_z + height_m
    head_len = DEFAULT_BONE_LENGTHS_M["head"] * height_m / REFERENCE_HEIGHT_M
    neck_s = top_s - np.array([0.0, 0.0, head_len])
    RH, tH = fit(head_labels, "head")
    P[:, _P["head"]] = _to_world(RH, tH, top_s)
    P[:, _P["neck"]] = _to_world(RH, tH, neck_s)
    info["head_marker_above_top_mm"] = float(1e3 * (S["Top.Head"][2] - top_s[2]))
    return P, info


def _rajagopal_points(W, floor_z):
    """Our 18 points from the Rajagopal running markers (no static trial).

    Knee and ankle centres are functional (SCoRE/SARA between thigh, shank
    and foot clusters over the whole trial); neck and head are estimated from
    the trunk (the trial has no head markers).

    Returns
    -------
    points : ndarray, shape (F, 18, 3)
    info : dict
    """
    from ..skeleton.definition import DEFAULT_BONE_LENGTHS_M, REFERENCE_HEIGHT_M

    F = len(W["RASI"])
    P = np.zeros((F, len(names.POINTS), 3))
    info = {"cluster_rms_mm": {}, "functional_singular_ratio": {}}

    def fit(labels, what):
        X = _stack(W, labels)
        ref = _cluster_shape(X)
        R, t = rigid_fit(ref, X)
        res = np.linalg.norm(np.einsum("fij,mj->fmi", R, ref) + t[:, None] - X, axis=-1)
        info["cluster_rms_mm"][what] = float(1e3 * np.sqrt(np.mean(res ** 2)))
        return R, t

    hips = harrington_hip_centres(W["RASI"], W["LASI"], _mid(W, "RPSI", "LPSI"))
    for s in ("R", "L"):
        P[:, _P[f"hip.{s}"]] = hips[s]
        RT, tT = fit([f"{s}TH1", f"{s}TH2", f"{s}TH3"], f"thigh.{s}")
        RS, tS = fit([f"{s}TB1", f"{s}TB2", f"{s}TB3"], f"shank.{s}")
        RF, tF = fit([f"{s}CAL", f"{s}TOE", f"{s}MT5"], f"foot.{s}")
        # knee: on the functional flexion axis, at the foot of the
        # perpendicular from the hip centre (the axis is nearly perpendicular
        # to the femur's mechanical axis)
        c1, c2, n1, n2, sv = functional_joint(RT, tT, RS, tS)
        k = _closest_on_axis_to_point(c1, n1, np.mean(_to_local(RT, tT, hips[s]), axis=0))
        P[:, _P[f"knee.{s}"]] = 0.5 * (_to_world(RT, tT, c1 + k * n1) + _to_world(RS, tS, c2 + k * n2))
        info["functional_singular_ratio"][f"knee.{s}"] = float(sv[-1] / sv[-2])
        # ankle: on the functional axis, where it passes over the foot's long
        # axis (the heel-toe marker line)
        c1, c2, n1, n2, sv = functional_joint(RS, tS, RF, tF)
        cal = np.mean(_to_local(RF, tF, W[f"{s}CAL"]), axis=0)
        toe = np.mean(_to_local(RF, tF, W[f"{s}TOE"]), axis=0)
        k = _closest_on_axis_to_line(c2, n2, cal, toe - cal)
        P[:, _P[f"ankle.{s}"]] = 0.5 * (_to_world(RS, tS, c1 + k * n1) + _to_world(RF, tF, c2 + k * n2))
        info["functional_singular_ratio"][f"ankle.{s}"] = float(sv[-1] / sv[-2])
        # ball of the foot: the fifth metatarsal head's place along the foot's long axis
        P[:, _P[f"toe.{s}"]] = _project_on_line(W[f"{s}MT5"], W[f"{s}CAL"], W[f"{s}TOE"])
        P[:, _P[f"elbow.{s}"]] = _mid(W, f"{s}LEL", f"{s}MEL")
        P[:, _P[f"wrist.{s}"]] = _mid(W, f"{s}FAradius", f"{s}FAulna")
    pelvis = 0.5 * (hips["R"] + hips["L"])
    P[:, _P["pelvis"]] = pelvis
    gh, up = _shoulder_centres(W["RACR"], W["LACR"], pelvis)
    P[:, _P["shoulder.R"]], P[:, _P["shoulder.L"]] = gh["R"], gh["L"]
    # between the shoulders at their height (the skeleton's and the CMU
    # loader's convention), on the trunk's axis through the midpoint of C7
    # and the jugular notch (CLAV): the acromion markers swing with the
    # shoulder girdle, the thoracic inlet does not
    inlet = _mid(W, "C7", "CLAV")
    thorax = inlet - np.sum((inlet - 0.5 * (gh["R"] + gh["L"])) * up, -1, keepdims=True) * up
    P[:, _P["thorax"]] = thorax
    # no head markers: the height from the legs and trunk with the model's
    # proportions, then neck and head along the trunk's up axis
    L = {b: float(np.mean(np.linalg.norm(P[:, _P[names.BONE_ENDS[b][1]]] - P[:, _P[names.BONE_ENDS[b][0]]],
                                         axis=-1))) for b in ("femur.L", "femur.R", "tibia.L", "tibia.R")}
    back = float(np.mean(np.linalg.norm(thorax - pelvis, axis=-1)))
    ankle_h = float(np.mean([np.percentile(P[:, _P[f"ankle.{s}"], 2] - floor_z, 2) for s in ("L", "R")]))
    head_neck = (DEFAULT_BONE_LENGTHS_M["neck"] + DEFAULT_BONE_LENGTHS_M["head"]) / REFERENCE_HEIGHT_M
    height = (0.5 * (L["femur.L"] + L["femur.R"] + L["tibia.L"] + L["tibia.R"]) + ankle_h + back) / (1 - head_neck)
    scale = height / REFERENCE_HEIGHT_M
    P[:, _P["neck"]] = thorax + DEFAULT_BONE_LENGTHS_M["neck"] * scale * up
    P[:, _P["head"]] = P[:, _P["neck"]] + DEFAULT_BONE_LENGTHS_M["head"] * scale * up
    info["estimated_height_m"] = float(height)
    return P, info


# ---------------------------------------------------------------------------
# joint moments: OpenSim coordinates -> our dofs

# our dof -> (OpenSim ID column, sign).  Our conventions: hip flexion
# positive = thigh forward, knee flexion positive, ankle dorsiflexion positive
# (skeleton.definition); a generalized force has the sign of its coordinate.
# Gait2354: hip_flexion and ankle_angle (dorsiflexion) positive as ours,
# knee_angle_r in [-120, 10] deg, negative = flexion (the .osim's range; the
# walk's ik.mot reaches -60 deg in swing), so its moment changes sign.
# Rajagopal 2015: knee_angle_r in [0, 120] deg, positive = flexion.
MOMENT_MAPS = {
    "gait2354": {f"{b}.{x}.{d}": (f"{c}_{x.lower()}_moment", sign)
                 for x in ("L", "R")
                 for b, d, c, sign in (("femur", "flex", "hip_flexion", 1.0),
                                       ("tibia", "flex", "knee_angle", -1.0),
                                       ("metatarsal", "dorsiflex", "ankle_angle", 1.0))},
    "rajagopal2015": {f"{b}.{x}.{d}": (f"{c}_{x.lower()}_moment", 1.0)
                      for x in ("L", "R")
                      for b, d, c in (("femur", "flex", "hip_flexion"),
                                      ("tibia", "flex", "knee_angle"),
                                      ("metatarsal", "dorsiflex", "ankle_angle"))},
}


def _map_moments(moments, mapping, times):
    """OpenSim moments on our dof names, sampled at ``times`` (NaN outside the file)."""
    out, sources = {}, {}
    if moments is None:
        return out, sources
    inside = (times >= moments.times[0] - 1e-9) & (times <= moments.times[-1] + 1e-9)
    for dof, (column, sign) in mapping.items():
        v = sign * np.interp(times, moments.times, moments[column])
        out[dof] = np.where(inside, v, np.nan)
        sources[dof] = (column, sign)
    return out, sources


# ---------------------------------------------------------------------------
# assembling a Motion

def _remove_short(mask, n_min):
    """Clear runs of True shorter than n_min samples."""
    m = np.asarray(mask, bool).copy()
    d = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        if b - a < n_min:
            m[a:b] = False
    return m


def _sample_plates(grf, times, cutoff_hz):
    """Each plate low-passed and sampled at ``times``: force, centre of pressure, free torque.

    Force and moment about the origin are filtered (they are continuous
    through unloaded phases, unlike the centre of pressure) and the centre
    of pressure and free moment recomputed from them for the plate surface.
    """
    z0 = grf.ground_height_m
    out = {}
    for side, plate in grf.plates.items():
        f = lowpass(plate.force, grf.rate_hz, cutoff_hz)
        m = lowpass(plate.moment_about_origin(), grf.rate_hz, cutoff_hz)
        f = np.stack([np.interp(times, grf.times, f[:, k]) for k in range(3)], axis=1)
        m = np.stack([np.interp(times, grf.times, m[:, k]) for k in range(3)], axis=1)
        loaded = f[:, 2] > CONTACT_THRESHOLD_N
        fz = np.where(loaded, f[:, 2], 1.0)
        # m = p x f + tau (tau vertical) with p = (px, py, z0)
        px = (z0 * f[:, 0] - m[:, 1]) / fz
        py = (m[:, 0] + z0 * f[:, 1]) / fz
        cop = np.stack([px, py, np.full_like(px, z0)], axis=1)
        tau = np.zeros_like(f)
        tau[:, 2] = m[:, 2] - (px * f[:, 1] - py * f[:, 0])
        cop[~loaded] = np.nan
        tau[~loaded] = 0.0
        out[side] = {"force": f, "cop": cop, "free_torque": tau}
    return out


# below this vertical force the centre of pressure is too noisy to place (N)
_COP_RELIABLE_N = 100.0


def _hold_reliable(s, loaded):
    """Fill the loaded frames where ``s`` is NaN with the nearest valid value of the same loaded run."""
    out = np.full_like(s, np.nan)
    d = np.diff(np.concatenate([[0], loaded.astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
        idx = np.arange(a, b)
        good = idx[np.isfinite(s[a:b])]
        if len(good) == 0:
            continue
        nearest = good[np.abs(idx[:, None] - good[None, :]).argmin(axis=1)]
        out[a:b] = s[nearest]
    return out


def _foot_contacts(points, plates, min_frames=2):
    """Heel and ball contacts of each foot from its plate.

    A foot is on the ground while its plate's vertical force exceeds
    :data:`CONTACT_THRESHOLD_N`.  Its centre of pressure, projected on the
    horizontal line from the ankle point (0) to the toe point (1), decides
    which of them bear the load: the heel (``ankle.*``) while it is behind
    the ball (< 1), the ball (``toe.*``) while it is in front of the ankle
    (> 0), both in between - the two contact points can then reproduce the
    centre of pressure.

    Returns
    -------
    contacts : dict of str to ndarray of bool (F,)
    position : dict of str to ndarray (F,)
        The centre of pressure's place along the foot per side (NaN unloaded).
    """
    contacts, position = {}, {}
    for side in ("L", "R"):
        f = plates[side]["force"]
        cop = plates[side]["cop"]
        a = points[:, _P[f"ankle.{side}"]]
        b = points[:, _P[f"toe.{side}"]]
        u = (b - a) * np.array([1.0, 1.0, 0.0])
        length = np.maximum(np.linalg.norm(u, axis=1), 1e-3)
        s = np.sum((np.nan_to_num(cop) - a) * u, axis=1) / length ** 2
        loaded = f[:, 2] > CONTACT_THRESHOLD_N
        s = _hold_reliable(np.where(f[:, 2] > _COP_RELIABLE_N, s, np.nan), loaded)
        contacts[f"ankle.{side}"] = _remove_short(loaded & (s < 1.0), min_frames)
        contacts[f"toe.{side}"] = _remove_short(loaded & (s > 0.0), min_frames)
        position[side] = s
    return contacts, position


# a contact point this far above its flat-foot height has left the ground (m)
_LIFT_TOL_M = 0.015


def _drop_lifted(points, contacts, sole, min_frames=2):
    """End a heel (ball) contact where it has lifted while the ball (heel) still bears the load.

    The centre of pressure stays short of the ball of the foot after heel-off
    in walking (its place along the foot is ~0.87 while the heel rises by
    4 cm), so the plate alone keeps the heel "on the ground" too long.  A
    point higher than :data:`_LIFT_TOL_M` above its flat-foot height is
    released when the other point of the same foot is in contact and low; a
    loaded foot always keeps at least one contact point.
    """
    out = dict(contacts)
    for side in ("L", "R"):
        heel, ball = contacts[f"ankle.{side}"], contacts[f"toe.{side}"]
        heel_up = points[:, _P[f"ankle.{side}"], 2] > sole["ankle"] + _LIFT_TOL_M
        ball_up = points[:, _P[f"toe.{side}"], 2] > sole["toe"] + _LIFT_TOL_M
        new_heel = heel & ~(heel_up & ball & ~ball_up)
        new_ball = ball & ~(ball_up & heel & ~heel_up)
        out[f"ankle.{side}"] = _remove_short(new_heel, min_frames) | (new_heel & ~new_ball)
        out[f"toe.{side}"] = _remove_short(new_ball, min_frames) | (new_ball & ~new_heel)
    return out


def _belt_velocity(points, times, contacts, sole):
    """Horizontal belt velocity (3,) in the laboratory.

    The median velocity of the feet while they are flat on the belt (heel
    and ball both in contact and within :data:`_LIFT_TOL_M` of their
    flat-foot heights): the heel and toe rockers move the contact points
    relative to the belt and would bias it.
    """
    v = []
    for side in ("L", "R"):
        a, b = points[:, _P[f"ankle.{side}"]], points[:, _P[f"toe.{side}"]]
        flat = (contacts[f"ankle.{side}"] & contacts[f"toe.{side}"]
                & (a[:, 2] < sole["ankle"] + _LIFT_TOL_M) & (b[:, 2] < sole["toe"] + _LIFT_TOL_M))
        for x in (a, b):
            v.append(np.gradient(x, times, axis=0)[flat])
    v = np.concatenate(v)
    if len(v) < 5:
        raise OpenSimFormatError("fewer than 5 flat-foot frames: cannot measure the belt speed; "
                                 "widen time_range")
    out = np.median(v, axis=0)
    out[2] = 0.0
    return out


def _sole_heights(points, contacts):
    """Heel and ball heights above the floor while the foot is flat (both in contact)."""
    heel, ball = [], []
    for side in ("L", "R"):
        flat = contacts[f"ankle.{side}"] & contacts[f"toe.{side}"]
        if flat.sum() < 3:
            continue
        heel.append(points[flat, _P[f"ankle.{side}"], 2])
        ball.append(points[flat, _P[f"toe.{side}"], 2])
    if not heel:
        raise OpenSimFormatError("no frame with a flat foot (heel and ball both loaded): cannot "
                                 "measure the sole heights; widen time_range")
    return {"ankle": float(np.median(np.concatenate(heel))), "toe": float(np.median(np.concatenate(ball)))}


def _build_motion(name, markers, P_lab, grf, mass_kg, height_m, fps, time_range, grf_lowpass_hz,
                  moments, moment_map, meta):
    from scipy.interpolate import CubicSpline

    from ..skeleton import standing_height
    from .motions import Motion, measured_lengths, symmetric_lengths

    t_mark = markers.times
    lo = max(t_mark[0], grf.times[0])
    hi = min(t_mark[-1], grf.times[-1])
    if time_range is not None:
        a, b = (float(v) for v in time_range)
        if not (lo - 1e-9 <= a < b <= hi + 1e-9):
            raise ValueError(f"time_range: expected {lo:.3f} <= start < end <= {hi:.3f} s (the markers' "
                             f"and plates' common span), got ({a}, {b})")
        lo, hi = a, b
    fps = float(markers.rate_hz if fps is None else fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps: expected a positive frame rate, got {fps!r}")
    n = int(np.floor((hi - lo) * fps + 1e-6)) + 1
    if n < 3:
        raise ValueError(f"time_range: {hi - lo:.3f} s gives fewer than 3 frames at {fps} fps")
    times = lo + np.arange(n) / fps
    P = CubicSpline(t_mark, P_lab, axis=0)(times)
    cutoff = 0.4 * fps if grf_lowpass_hz is None else float(grf_lowpass_hz)
    plates = _sample_plates(grf, times, min(cutoff, 0.45 * grf.rate_hz))
    contacts, cop_along = _foot_contacts(P, plates)
    P[..., 2] -= grf.ground_height_m
    for side in plates:
        plates[side]["cop"][:, 2] -= grf.ground_height_m
    sole = _sole_heights(P, contacts)
    contacts = _drop_lifted(P, contacts, sole)
    belt = _belt_velocity(P, times, contacts, sole)
    shift = -belt[None, :] * (times - times[0])[:, None]
    P = P + shift[:, None, :]
    for side in plates:
        plates[side]["cop"] = plates[side]["cop"] + shift
    shift[:, 2] = -grf.ground_height_m
    lengths = measured_lengths(P).mean(axis=0)
    sym = symmetric_lengths(lengths)
    model_height = standing_height(sym, sole["ankle"])
    mom, sources = _map_moments(moments, moment_map, times)
    ref = OpenSimReference(times_s=times, grf=plates, moments=mom, moment_sources=sources,
                           mass_kg=float(mass_kg), grf_lowpass_hz=float(cutoff), belt_velocity=belt,
                           frame_shift=shift)
    meta = dict(meta, reference=ref, time_range_s=(float(times[0]), float(times[-1])),
                fps_markers=float(markers.rate_hz), fps_plates=float(grf.rate_hz),
                belt_speed_mps=float(np.linalg.norm(belt)), model_height_m=float(model_height),
                cop_along_foot=cop_along, mirrored=False)
    height = float(height_m) if height_m is not None else float(model_height)
    return Motion(name, fps, P, None, lengths, sole, contacts, float(mass_kg), height, 1, meta)


def subclip(motion, first, last):
    """:meth:`Motion.subclip` that also cuts ``meta["reference"]`` to the same frames."""
    out = motion.subclip(first, last)
    s = slice(int(first) - motion.frame_start, int(last) - motion.frame_start + 1)
    ref = motion.meta.get("reference")
    if isinstance(ref, OpenSimReference):
        out.meta["reference"] = ref.subset(s)
        out.meta["time_range_s"] = (float(ref.times_s[s][0]), float(ref.times_s[s][-1]))
    if "cop_along_foot" in motion.meta:
        out.meta["cop_along_foot"] = {k: v[s].copy() for k, v in motion.meta["cop_along_foot"].items()}
    return out


# ---------------------------------------------------------------------------
# the two trials

GAIT2354_MASS_KG = 72.6
GAIT2354_HEIGHT_M = 1.80
RAJAGOPAL_MASS_KG = 72.84


def _folder(evaldata_dir, sub, files):
    d = os.path.join(os.fspath(evaldata_dir), "opensim", sub)
    if not os.path.isdir(d) and os.path.isdir(os.path.join(os.fspath(evaldata_dir), sub)):
        d = os.path.join(os.fspath(evaldata_dir), sub)
    missing = [f for f in files if not os.path.exists(os.path.join(d, f))]
    if missing:
        raise FileNotFoundError(f"{d}: missing {', '.join(missing)}; pass the evaldata folder "
                                "(the one holding opensim/)")
    return d


def load_gait2354_walk(evaldata_dir, fps=None, time_range=None, lowpass_hz=6.0, grf_lowpass_hz=None):
    """The OpenSim Gait2354 walking trial (subject01_walk1) as a Motion.

    Parameters
    ----------
    evaldata_dir : str
        The folder holding ``opensim/gait2354_walk/``.
    fps : float or None
        Frame rate of the Motion; None keeps the markers' 60 Hz (resampled
        with a cubic spline after filtering).
    time_range : (float, float) or None
        Start and end on the recording's clock (s); None: the whole trial
        (0-2.5 s).  OpenSim's inverse dynamics covers 0.4-1.6 s.
    lowpass_hz : float or None
        Marker low-pass cut-off (4th-order zero-lag Butterworth); 6 Hz, as
        OpenSim's inverse dynamics of this trial filtered its coordinates.
    grf_lowpass_hz : float or None
        Force-plate low-pass before sampling at the frames; None: 0.4 * fps.

    Returns
    -------
    Motion
        Belt frame, Z up, floor at z = 0 (the plates' surface); contacts from
        the plates; mass 72.6 kg, height 1.80 m; ``meta["reference"]`` an
        :class:`OpenSimReference` with both plates and OpenSim's hip, knee
        and ankle moments mapped onto our dofs (:data:`MOMENT_MAPS` "gait2354").
    """
    files = ("subject01_walk1.trc", "subject01_static.trc", "subject01_walk1_grf.mot",
             "subject01_walk1_grf.xml", "inverse_dynamics.sto")
    d = _folder(evaldata_dir, "gait2354_walk", files)
    markers = load_opensim_trc(os.path.join(d, files[0]))
    static = load_opensim_trc(os.path.join(d, files[1]))
    grf = load_grf_mot(os.path.join(d, files[2]), os.path.join(d, files[3]))
    moments = load_id_sto(os.path.join(d, files[4]))
    W = {m: lowpass(markers[m], markers.rate_hz, lowpass_hz) for m in markers.names}
    S = {m: np.median(static[m], axis=0) for m in static.names}
    P, info = _gait2354_points(W, S, GAIT2354_HEIGHT_M, grf.ground_height_m)
    meta = {"source": d, "format": "opensim", "model": "gait2354", "lowpass_hz": lowpass_hz,
            "points": info, "moments_source": moments.source,
            "id_lowpass_hz": id_coordinates_lowpass(os.path.join(d, "subject01_Setup_InverseDynamics.xml"))}
    return _build_motion("opensim_gait2354_walk", markers, P, grf, GAIT2354_MASS_KG, GAIT2354_HEIGHT_M,
                         fps, time_range, grf_lowpass_hz, moments, MOMENT_MAPS["gait2354"], meta)


def load_rajagopal_run(evaldata_dir, fps=None, time_range=None, lowpass_hz=10.0, grf_lowpass_hz=None):
    """The OpenSim Rajagopal running trial as a Motion.

    Parameters
    ----------
    evaldata_dir : str
        The folder holding ``opensim/rajagopal_run/``.
    fps : float or None
        None keeps the markers' 100 Hz.
    time_range : (float, float) or None
        None: the whole trial (0.23-5.32 s).
    lowpass_hz : float or None
        Marker low-pass cut-off (Hz).
    grf_lowpass_hz : float or None
        None: 0.4 * fps.

    Returns
    -------
    Motion
        As :func:`load_gait2354_walk`; mass 72.84 kg, height estimated from
        the legs and trunk (no head markers); ``meta["reference"].moments``
        is empty: the folder has OpenSim's setup but not its inverse-dynamics
        output.  If an ``inverse_dynamics.sto`` is added to the folder it is
        read with :data:`MOMENT_MAPS` "rajagopal2015".
    """
    files = ("motion_capture_run.trc", "grf_run.mot", "grf_run.xml")
    d = _folder(evaldata_dir, "rajagopal_run", files)
    markers = load_opensim_trc(os.path.join(d, files[0]))
    grf = load_grf_mot(os.path.join(d, files[1]), os.path.join(d, files[2]))
    id_path = os.path.join(d, "inverse_dynamics.sto")
    moments = load_id_sto(id_path) if os.path.exists(id_path) else None
    W = {m: lowpass(markers[m], markers.rate_hz, lowpass_hz) for m in markers.names}
    P, info = _rajagopal_points(W, grf.ground_height_m)
    meta = {"source": d, "format": "opensim", "model": "rajagopal2015", "lowpass_hz": lowpass_hz,
            "points": info, "moments_source": None if moments is None else moments.source}
    return _build_motion("opensim_rajagopal_run", markers, P, grf, RAJAGOPAL_MASS_KG,
                         info["estimated_height_m"], fps,
                         time_range, grf_lowpass_hz, moments, MOMENT_MAPS["rajagopal2015"], meta)


# ---------------------------------------------------------------------------
# the true motion in the skeleton's coordinates, and what it implies

# a femur twist of 1 rad costs as much as a 3 cm misfit of the leg's points
_LEG_TWIST_WEIGHT = 1e-3


def _continuous_legs(q_ik, points, lengths, twist_weight=_LEG_TWIST_WEIGHT, iterations=50):
    """Leg coordinates re-solved frame by frame from a bent-knee frame, with a twist prior.

    Analytic IK (``skeleton.ik``) picks the femur twist from the knee's
    bending plane; near a straight knee that plane is noise, and recorded
    walking flips the twist by up to 2.6 rad (with the foot's swing turning
    the other way) between frames.  Here each leg's six coordinates follow
    the previous frame (Levenberg-Marquardt on the knee, ankle and toe
    points) with a small penalty on the femur twist, so they stay
    continuous and the twist stays near zero where the points do not fix it.
    """
    import casadi as ca

    from ..skeleton import DOF_NAMES, N_DOFS, casadi_fk_function

    fk = casadi_fk_function()
    out = q_ik.copy()
    L = ca.DM(np.asarray(lengths, float))
    for side in ("L", "R"):
        idx = [i for i, n in enumerate(DOF_NAMES)
               if n.startswith((f"femur.{side}.", f"tibia.{side}.", f"metatarsal.{side}."))]
        pts = [_P[f"{p}.{side}"] for p in ("knee", "ankle", "toe")]
        x = ca.SX.sym("x", len(idx))
        qf = ca.SX.sym("qf", N_DOFS)
        target = ca.SX.sym("P", 3, len(pts))
        qq = ca.vertcat(*[x[idx.index(i)] if i in idx else qf[i] for i in range(N_DOFS)])
        twist = idx.index(DOF_NAMES.index(f"femur.{side}.twist"))
        r = ca.vertcat(ca.reshape(fk(qq, L)[:, pts] - target, -1, 1), np.sqrt(twist_weight) * x[twist])
        f = ca.Function("leg_residual", [x, qf, target], [r, ca.jacobian(r, x)])

        def solve(x0, qk, Pk):
            xk, lam = x0.copy(), 1e-3
            rr, J = f(xk, qk, Pk.T)
            rr, J = np.asarray(rr).ravel(), np.asarray(J)
            cost = rr @ rr
            for _ in range(iterations):
                H = J.T @ J
                dx = np.linalg.solve(H + lam * (np.diag(np.diag(H)) + 1e-9 * np.eye(len(idx))), -(J.T @ rr))
                rn, Jn = f(xk + dx, qk, Pk.T)
                rn = np.asarray(rn).ravel()
                if rn @ rn < cost:
                    xk, rr, J, cost = xk + dx, rn, np.asarray(Jn), rn @ rn
                    lam = max(lam / 3.0, 1e-9)
                    if np.abs(dx).max() < 1e-10:
                        break
                else:
                    lam *= 4.0
                    if lam > 1e8:
                        break
            return xk

        k0 = int(np.argmax(np.abs(q_ik[:, DOF_NAMES.index(f"tibia.{side}.flex")])))
        out[k0, idx] = solve(q_ik[k0, idx], q_ik[k0], points[k0, pts])
        for k in range(k0 + 1, len(points)):
            out[k, idx] = solve(out[k - 1, idx], q_ik[k], points[k, pts])
        for k in range(k0 - 1, -1, -1):
            out[k, idx] = solve(out[k + 1, idx], q_ik[k], points[k, pts])
    return out


def model_motion(motion):
    """The motion made exactly representable by the skeleton, with continuous coordinates.

    :meth:`Motion.rigidified` (left/right-averaged mean lengths, analytic IK)
    with the legs re-solved continuously (see :func:`_continuous_legs`); the
    points are the forward kinematics of the result.

    Returns
    -------
    Motion
        ``q`` set; ``meta["model_fit_mm"]`` = (mean, max) distance of the
        model's points from the data's (mm).
    """
    from ..skeleton import forward_kinematics

    rigid = motion.rigidified()
    q = _continuous_legs(rigid.q, rigid.points, rigid.lengths)
    P = forward_kinematics(q, rigid.lengths)
    err = np.linalg.norm(P - motion.points, axis=-1) * 1e3
    meta = dict(rigid.meta, model_fit_mm=(float(err.mean()), float(err.max())))
    return replace(rigid, points=P, q=q, meta=meta)


def _second_derivative(x, fps):
    return np.gradient(np.gradient(x, 1.0 / fps, axis=0), 1.0 / fps, axis=0)


def oracle_ground_reaction(motion, model=None, sex="male"):
    """Total ground reaction force implied by the motion: ``m (a_com - g)``.

    Parameters
    ----------
    motion : Motion
        An OpenSim trial (or any motion with ``mass_kg``).
    model : Motion, optional
        Its :func:`model_motion` (computed when None).
    sex : str
        de Leva's table for the segment masses.

    Returns
    -------
    ndarray, shape (F, 3)
        N, world frame; the centre of mass of the skeleton's de Leva bodies,
        differentiated twice by central differences (one-sided at the ends).
    """
    from ..dynamics import body_parameters, com_position

    model = model_motion(motion) if model is None else model
    params = body_parameters(model.lengths, motion.mass_kg, sex)
    com = com_position(model.q, model.lengths, params)
    return motion.mass_kg * (_second_derivative(com, motion.fps) + np.array([0.0, 0.0, 9.81]))


def _wrench_generalized(q, lengths, point, force, cop, free_torque):
    """``J^T`` of a force at ``cop`` plus a free moment, on the body carrying ``point``, (F, 37)."""
    from ..dynamics import contact_jacobian, contact_position

    J0 = contact_jacobian(q, lengths, point)
    p0 = contact_position(q, lengths, point)
    # the body's angular-velocity Jacobian from three offset points:
    # v_k - v_0 = w x r_k with r_k orthogonal of length h, so w = sum r_k x (v_k - v_0) / (2 h^2)
    h = 0.1
    Jw = np.zeros_like(J0)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        rk = contact_position(q, lengths, point, offset=e) - p0
        Jw += np.cross(rk[:, :, None], contact_jacobian(q, lengths, point, offset=e) - J0, axis=1)
    Jw /= 2.0 * h * h
    moment = np.cross(np.nan_to_num(cop - p0), force) + free_torque
    return np.einsum("fij,fi->fj", J0, force) + np.einsum("fij,fi->fj", Jw, moment)


def oracle_joint_torques(motion, model=None, sex="male"):
    """Joint torques of the skeleton driven by the measured plates (inverse dynamics).

    ``u = M q'' + C + h - sum J^T (plate wrench)``, the plates' forces
    applied at their centres of pressure on the feet (with the free moment),
    coordinates from :func:`model_motion` differentiated by central
    differences.  The root rows are what the plates fail to explain.

    Returns
    -------
    torques : dict of str to ndarray (F,)
        Every actuated dof (N m).
    residual_force : ndarray, shape (F, 3)
        The root residual as a world force (N): ``m (a_com - g)`` minus the
        plates' sum.
    residual_moment : ndarray, shape (F, 3)
        About the pelvis point (N m).
    """
    from ..dynamics import body_parameters, inverse_dynamics, root_wrench
    from ..skeleton import ACTUATED_DOF_NAMES, DOF_INDEX

    ref = motion.meta.get("reference")
    if not isinstance(ref, OpenSimReference):
        raise ValueError("motion: expected an OpenSim trial (meta['reference'] holds its plates)")
    model = model_motion(motion) if model is None else model
    q, L = model.q, model.lengths
    params = body_parameters(L, motion.mass_kg, sex)
    qd = np.gradient(q, 1.0 / motion.fps, axis=0)
    qdd = np.gradient(qd, 1.0 / motion.fps, axis=0)
    tau = inverse_dynamics(q, qd, qdd, L, params)
    for side in ("L", "R"):
        g = ref.grf[side]
        tau = tau - _wrench_generalized(q, L, f"ankle.{side}", g["force"], g["cop"], g["free_torque"])
    force, moment = root_wrench(q, tau[:, :6])
    return {n: tau[:, DOF_INDEX[n]] for n in ACTUATED_DOF_NAMES}, force, moment
