"""Forces and torques to CSV and OpenSim files; the armature to BVH.

The writers take a :class:`Loads` (read back from the scene by
``forces_io.read_loads``, or built from a result with ``Loads.from_motion``)
and are numpy only; only
:func:`export_bvh` needs Blender.  Every file is written atomically.

Time: ``time_s = (clip frame - 1) / fps`` (clip frame 1 is the video's first
image, ``solvers.formats.capture.VIDEO_FIRST_FRAME``).

CSV (one row per frame)
    ``frame, time_s``, then per contact point ``<point>.force_{x,y,z}_N``,
    ``<point>.position_{x,y,z}_m``, ``<point>.in_contact`` (0/1), then per actuated
    dof ``<dof>_Nm``; world frame of the result (Z up, m, N, N m).

OpenSim (``.mot`` ground reactions, ``.sto`` joint moments)
    Storage files, header ``version=1 / nRows / nColumns / inDegrees=no /
    endheader``, tab-separated.  Ground reactions follow OpenSim's external
    loads naming: for each foot (``R_`` = ``ankle.R`` + ``toe.R``, ``L_`` the
    left) ``<prefix>ground_force_v{x,y,z}`` (N), ``<prefix>ground_force_p{x,y,z}``
    (centre of pressure, m, on the ground plane) and ``<prefix>ground_torque_{x,y,z}``
    (free moment, N m, about the centre of pressure); other contact points
    (a hand on a bar) get their own prefix (``wrist_R_``) with the point itself as
    application point.  The companion ``_grf.xml`` is an ExternalLoads file
    applying the feet to ``calcn_r`` / ``calcn_l``.  Joint moments are the
    result's torques, columns ``<dof>_moment``.

    Axes: OpenSim's ground frame is Y up, X forward, Z to the right, while the
    result's world is Z up with the actor facing -Y at rest.  Vectors and
    points are converted by the proper rotation :data:`OPENSIM_FROM_WORLD`::

        x_opensim = -y_world,  y_opensim = z_world,  z_opensim = -x_world

    so an actor facing Blender's front view walks along +X in OpenSim.
"""

import csv
import io
import os

import numpy as np

from ..solvers import names
from ..solvers.filters import lowpass
from ..solvers.formats.atomic import write_text_atomic
from ..solvers.formats.capture import VIDEO_FIRST_FRAME

__all__ = ["Loads", "OPENSIM_FROM_WORLD", "FOOT_GROUPS", "frame_times", "loads_csv_text",
           "write_loads_csv", "read_loads_csv", "ground_reactions", "joint_moments",
           "storage_text", "write_storage", "read_storage", "external_loads_xml",
           "write_opensim", "export_bvh", "lowpassed_torques"]

OPENSIM_FROM_WORLD = np.array([[0.0, -1.0, 0.0],
                               [0.0, 0.0, 1.0],
                               [-1.0, 0.0, 0.0]])

# prefix, contact points, OpenSim body of the standard gait models
FOOT_GROUPS = (("R_", ("ankle.R", "toe.R"), "calcn_r"),
               ("L_", ("ankle.L", "toe.L"), "calcn_l"))
# below this vertical force (N) a foot's centre of pressure is undefined: the
# force-weighted mean of its contact points is used instead
_MIN_VERTICAL_N = 1.0


def frame_times(frames, fps):
    """Seconds of clip frames: ``(frame - 1) / fps``."""
    if not fps > 0:
        raise ValueError(f"fps: expected a positive frame rate, got {fps!r}")
    return (np.asarray(frames, float) - VIDEO_FIRST_FRAME) / float(fps)


def _fmt(x):
    return f"{x:.9g}"


class Loads:
    """An actor's forces and torques read back from the scene, per scene frame.

    Attributes
    ----------
    actor : str
    frames : ndarray of int, shape (F,)
        Clip frames (scene frame minus the import's frame offset).
    mass_kg : float
    points : list of str
        Contact points, ``names.POINTS`` order.
    force, position : ndarray, shape (F, P, 3)
        World force (N) and application point (m) per contact point.
    in_contact : ndarray of bool, shape (F, P)
    torque_names : list of str
        Actuated dof names (``femur.L.flex``).
    torques : ndarray, shape (F, T)
        N m.
    """

    def __init__(self, actor, frames, mass_kg, points, force, position, in_contact,
                 torque_names, torques):
        self.actor, self.frames, self.mass_kg = actor, np.asarray(frames), float(mass_kg)
        self.points = list(points)
        self.force, self.position = np.asarray(force, float), np.asarray(position, float)
        self.in_contact = np.asarray(in_contact, bool)
        self.torque_names, self.torques = list(torque_names), np.asarray(torques, float)

    @classmethod
    def from_motion(cls, motion):
        """The loads of a ``result_pose.ActorMotion`` (no Blender data involved)."""
        F = len(motion.frames)
        points = [t.point for t in motion.contacts]
        force = np.zeros((F, len(points), 3))
        position = np.zeros((F, len(points), 3))
        contact = np.zeros((F, len(points)), bool)
        for j, t in enumerate(motion.contacts):
            idx = np.searchsorted(motion.frames, t.frames)
            position[:, j] = motion.joints[:, names.POINT_INDEX[t.point]]
            force[idx, j], position[idx, j], contact[idx, j] = t.force, t.position, True
        return cls(motion.name, motion.frames, motion.mass_kg, points, force, position, contact,
                   motion.torque_names, motion.torques)


def lowpassed_torques(loads, fps, cutoff_hz):
    """``loads`` with its torques low-passed at ``cutoff_hz`` (zero-lag Butterworth,
    ``solvers.filters.lowpass``); the forces unchanged.  0 or None: ``loads`` itself.

    The solved torques are each frame's, and OpenSim's inverse dynamics usually
    filters its coordinates at 6 Hz first: filtered alike, a recorded walk's hip
    moments correlate 0.71-0.86 with OpenSim's instead of 0.23-0.36 (three noise
    draws; ``docs/design/opensim-benchmark.md``, "Session 25").

    Raises
    ------
    ValueError
        A cut-off at or above half the frame rate, frames not consecutive, or too
        few frames to filter.
    """
    if not cutoff_hz:
        return loads
    frames = np.asarray(loads.frames)
    if len(frames) > 1 and np.any(np.diff(frames) != 1):
        raise ValueError("torque low-pass: the result's frames are not consecutive; export without it")
    try:
        torques = lowpass(loads.torques, float(fps), float(cutoff_hz), axis=0)
    except ValueError as err:
        raise ValueError(f"torque low-pass: {str(err).partition(': ')[2]}") from None
    return Loads(loads.actor, loads.frames, loads.mass_kg, loads.points, loads.force, loads.position,
                 loads.in_contact, loads.torque_names, torques)


# ---------------------------------------------------------------- CSV

def loads_csv_text(loads, fps):
    """The CSV text of ``loads`` (see module docstring for the columns)."""
    header = ["frame", "time_s"]
    cols = [np.asarray(loads.frames, float), frame_times(loads.frames, fps)]
    for j, p in enumerate(loads.points):
        header += [f"{p}.force_{a}_N" for a in "xyz"] + [f"{p}.position_{a}_m" for a in "xyz"]
        header.append(f"{p}.in_contact")
        cols += [loads.force[:, j, k] for k in range(3)] + [loads.position[:, j, k] for k in range(3)]
        cols.append(loads.in_contact[:, j].astype(float))
    header += [f"{n}_Nm" for n in loads.torque_names]
    cols += [loads.torques[:, k] for k in range(len(loads.torque_names))]
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    ints = {0} | {2 + 7 * j + 6 for j in range(len(loads.points))}
    for i in range(len(loads.frames)):
        w.writerow([str(int(c[i])) if k in ints else _fmt(c[i]) for k, c in enumerate(cols)])
    return out.getvalue()


def write_loads_csv(path, loads, fps):
    """Write the CSV of ``loads`` to ``path`` atomically."""
    write_text_atomic(path, loads_csv_text(loads, fps))


def read_loads_csv(path):
    """Read a CSV written by :func:`write_loads_csv`: ``{column: ndarray}`` (in order)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))
    return {h: data[:, k] for k, h in enumerate(header)}


# ---------------------------------------------------------------- OpenSim

def _to_opensim(v):
    return np.asarray(v, float) @ OPENSIM_FROM_WORLD.T


def _groups(points):
    groups, used = [], set()
    for prefix, members, body in FOOT_GROUPS:
        present = [p for p in members if p in points]
        if present:
            groups.append((prefix, present, body))
            used.update(present)
    for p in points:
        if p not in used:
            groups.append((p.replace(".", "_") + "_", [p], ""))
    return groups


def ground_reactions(loads, fps):
    """OpenSim ground-reaction columns of ``loads``.

    Returns
    -------
    labels : list of str
        ``"time"`` first.
    data : ndarray, shape (F, len(labels))
    groups : list of (prefix, points, body)
        One external force per group (feet first).
    """
    F = len(loads.frames)
    groups = _groups(loads.points)
    vp_labels, vp_cols, t_labels, t_cols = [], [], [], []
    for prefix, members, _ in groups:
        idx = [loads.points.index(p) for p in members]
        f = loads.force[:, idx] * loads.in_contact[:, idx, None]      # (F, n, 3)
        x = loads.position[:, idx]
        total = f.sum(axis=1)
        if len(idx) == 1:
            cop = x[:, 0].copy()
            torque = np.zeros((F, 3))
        else:
            moment = np.cross(x, f).sum(axis=1)                          # about the origin
            fz = total[:, 2]
            cop = np.zeros((F, 3))
            ok = fz > _MIN_VERTICAL_N
            cop[ok, 0] = -moment[ok, 1] / fz[ok]
            cop[ok, 1] = moment[ok, 0] / fz[ok]
            w = np.linalg.norm(f, axis=-1)
            wsum = w.sum(axis=1)
            fallback = ~ok & (wsum > 0)
            cop[fallback] = (x[fallback] * w[fallback, :, None]).sum(1) / wsum[fallback, None]
            torque = moment - np.cross(cop, total)                       # free moment
        vp_labels += [f"{prefix}ground_force_v{a}" for a in "xyz"]
        vp_labels += [f"{prefix}ground_force_p{a}" for a in "xyz"]
        vp_cols += [_to_opensim(total), _to_opensim(cop)]
        t_labels += [f"{prefix}ground_torque_{a}" for a in "xyz"]
        t_cols.append(_to_opensim(torque))
    time = frame_times(loads.frames, fps)[:, None]
    data = np.concatenate([time] + vp_cols + t_cols, axis=1) if groups else time
    return ["time"] + vp_labels + t_labels, data, groups


def joint_moments(loads, fps):
    """``(labels, data)`` of the joint moments: ``time``, ``<dof>_moment`` (N m)."""
    labels = ["time"] + [f"{n}_moment" for n in loads.torque_names]
    data = np.concatenate([frame_times(loads.frames, fps)[:, None], loads.torques], axis=1)
    return labels, data


def storage_text(title, labels, data, in_degrees=False):
    """Text of an OpenSim Storage (``.sto`` / ``.mot``) file, version 1."""
    data = np.asarray(data, float)
    if data.ndim != 2 or data.shape[1] != len(labels):
        raise ValueError(f"data: expected shape (rows, {len(labels)}), got {data.shape}")
    lines = [title, "version=1", f"nRows={data.shape[0]}", f"nColumns={data.shape[1]}",
             f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(labels)]
    lines += ["\t".join(_fmt(v) for v in row) for row in data]
    return "\n".join(lines) + "\n"


def write_storage(path, labels, data, title=None, in_degrees=False):
    """Write an OpenSim Storage file atomically (``title`` defaults to the file name)."""
    title = os.path.basename(path) if title is None else title
    write_text_atomic(path, storage_text(title, labels, data, in_degrees))


def read_storage(path):
    """Read an OpenSim Storage / motion file (version 1 headers and the older
    ``datacolumns``/``datarows`` ones).

    Returns
    -------
    header : dict
        ``key -> value`` strings of the header (``"title"`` for a bare first line).
    labels : list of str
    data : ndarray, shape (nRows, nColumns)

    Raises
    ------
    ValueError
        No ``endheader`` line, or the rows disagree with the labels.
    """
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    header = {}
    for i, line in enumerate(lines):
        text = line.strip()
        if text == "endheader":
            break
        if "=" in text:
            k, v = text.split("=", 1)
            header[k.strip()] = v.strip()
        elif text:
            parts = text.split(None, 1)
            if i == 0 and len(parts) == 1:
                header["title"] = parts[0]
            else:
                header[parts[0]] = parts[1] if len(parts) > 1 else ""
    else:
        raise ValueError(f"{path}: no 'endheader' line: not an OpenSim storage file")
    labels = lines[i + 1].split()
    rows = [r.split() for r in lines[i + 2:] if r.strip()]
    data = np.array(rows, dtype=float) if rows else np.zeros((0, len(labels)))
    if data.shape[1] != len(labels):
        raise ValueError(f"{path}: {data.shape[1]} values per row for {len(labels)} labels")
    return header, labels, data


def external_loads_xml(name, datafile, groups):
    """An OpenSim ExternalLoads document applying each ground-reaction group."""
    forces = []
    for prefix, _, body in groups:
        forces.append(f"""\t\t\t<ExternalForce name="{prefix.rstrip('_')}">
\t\t\t\t<applied_to_body>{body or 'UNASSIGNED'}</applied_to_body>
\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>
\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>
\t\t\t\t<force_identifier>{prefix}ground_force_v</force_identifier>
\t\t\t\t<point_identifier>{prefix}ground_force_p</point_identifier>
\t\t\t\t<torque_identifier>{prefix}ground_torque_</torque_identifier>
\t\t\t</ExternalForce>""")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<OpenSimDocument Version="40000">\n'
            f'\t<ExternalLoads name="{name}">\n\t\t<objects>\n' + "\n".join(forces)
            + f"\n\t\t</objects>\n\t\t<groups/>\n\t\t<datafile>{datafile}</datafile>\n"
            "\t</ExternalLoads>\n</OpenSimDocument>\n")


def write_opensim(path, loads, fps):
    """Write ``<base>.mot`` (ground reactions), ``<base>_grf.xml`` (external loads)
    and ``<base>_moments.sto`` (joint moments) for ``path`` = ``<base>.mot``.

    Returns
    -------
    list of str
        The files written.
    """
    base = path[:-4] if path.lower().endswith((".mot", ".sto")) else path
    mot, xml, sto = base + ".mot", base + "_grf.xml", base + "_moments.sto"
    labels, data, groups = ground_reactions(loads, fps)
    write_storage(mot, labels, data)
    write_text_atomic(xml, external_loads_xml(f"{loads.actor} ground reactions",
                                              os.path.basename(mot), groups))
    mlabels, mdata = joint_moments(loads, fps)
    write_storage(sto, mlabels, mdata, title=f"{loads.actor} joint moments (VideoMocap)")
    return [mot, xml, sto]


# ---------------------------------------------------------------- BVH

def export_bvh(context, arm_obj, filepath, frame_start, frame_end, global_scale=1.0):
    """Write ``arm_obj``'s animation as BVH with Blender's exporter (io_anim_bvh).

    The file is in the armature's space (Blender's Z up): Blender's BVH importer
    reads it back with ``axis_forward='Y', axis_up='Z'``.  The three bones
    leaving the pelvis hang off a channel-less root joint the exporter adds.

    Context contract: any mode in which ``context.scene.frame_set`` works; the
    current frame is restored.  Returns the operator's result set.
    """
    import addon_utils
    import bpy
    if not hasattr(bpy.ops.export_anim, "bvh") or not _bvh_enabled():
        addon_utils.enable("io_anim_bvh", default_set=False)
    with context.temp_override(object=arm_obj, active_object=arm_obj,
                               selected_objects=[arm_obj], selected_editable_objects=[arm_obj]):
        return bpy.ops.export_anim.bvh(filepath=filepath, check_existing=False,
                                       frame_start=int(frame_start), frame_end=int(frame_end),
                                       global_scale=float(global_scale), rotate_mode='NATIVE',
                                       root_transform_only=False)


def _bvh_enabled():
    import addon_utils
    return addon_utils.check("io_anim_bvh")[1]
