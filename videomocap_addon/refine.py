"""Refinement math (paper §5.3) and review figures, on plain documents: no bpy.

* :func:`segment_for_frame`: which keyframe segment(s) a correction at a frame
  affects: a frame between two keyframes is one segment; a keyframe is the
  two segments it joins.
* :func:`slice_capture`: the capture of one actor limited to a segment, with
  the previous result's camera made known, so the segment is solved in the
  same world frame as the rest of the motion.
* :func:`merge_segment`: the previous result with the segment's frames
  replaced by the re-solved ones.
* :func:`warm_request`: a segment re-solve for the long-lived solver
  (``python -m solvers serve``, paper §5.3): the whole capture and the
  previous physics result go to the solver, which re-solves only the
  segment warm-started from that result with its bone lengths, camera and
  key poses held, and returns the whole motion with only the segment's
  frames replaced (no merge here, no bone lengths of the segment's own);
  :func:`can_warm_start` says whether the previous result allows it.
* :func:`project_frame`, :func:`reprojection_errors`: the result's joints
  seen by its camera, and their distance to the 2D observations.

Frames are the clip's own frame numbers, as in the documents.
"""

import bisect
import copy
from dataclasses import dataclass

import numpy as np

from ..solvers import formats, names

__all__ = ["RefineError", "Segment", "segment_for_frame", "slice_capture", "merge_segment",
           "project_frame", "reprojection_errors", "ReprojectionErrors", "covers_every_frame",
           "can_warm_start", "warm_request"]


class RefineError(ValueError):
    """A refinement cannot be done; ``str()`` names the problem and the fix."""


@dataclass(frozen=True)
class Segment:
    """Frames ``lo..hi`` (keyframes) to re-solve around ``frame``.

    ``keep_lo`` / ``keep_hi``: the boundary keyframe is shared with a segment
    that is not re-solved, so the previous result keeps its pose there (the
    neighbouring motion was solved with it).
    """

    frame: int
    lo: int
    hi: int
    keep_lo: bool
    keep_hi: bool

    def replaces(self, frames):
        """Boolean mask of ``frames`` the re-solved segment replaces."""
        f = np.asarray(frames)
        inside = (f > self.lo) & (f < self.hi)
        if not self.keep_lo:
            inside |= f == self.lo
        if not self.keep_hi:
            inside |= f == self.hi
        return inside

    @property
    def label(self):
        """``"frames 10..20"``."""
        return f"frames {self.lo}..{self.hi}"


def segment_for_frame(keyframes, frame):
    """The :class:`Segment` a correction at ``frame`` affects.

    Raises
    ------
    RefineError
        Fewer than two keyframes, or ``frame`` outside the first..last keyframe.
    """
    keys = sorted({int(k) for k in keyframes})
    frame = int(frame)
    if len(keys) < 2:
        raise RefineError(f"{len(keys)} keyframe(s): mark at least the first and last frame "
                          "as keyframes (VideoMocap > Keyframes)")
    if not keys[0] <= frame <= keys[-1]:
        raise RefineError(f"frame {frame} is outside the keyframes {keys[0]}..{keys[-1]}: "
                          "go to a frame between the first and last keyframe")
    i = bisect.bisect_left(keys, frame)
    if keys[i] == frame:
        lo, hi = keys[max(i - 1, 0)], keys[min(i + 1, len(keys) - 1)]
    else:
        lo, hi = keys[i - 1], keys[i]
    return Segment(frame, lo, hi, keep_lo=lo != keys[0], keep_hi=hi != keys[-1])


def covers_every_frame(frames, lo, hi):
    """True when ``frames`` holds every frame ``lo..hi`` (a physics result there)."""
    have = set(int(f) for f in frames)
    return all(f in have for f in range(int(lo), int(hi) + 1))


def can_warm_start(previous_actor, keyframes):
    """True when ``previous_actor`` (solvers.formats.ActorResult) holds a physics motion
    (dofs and torques) at every frame from the first to the last of ``keyframes``."""
    keys = sorted(int(k) for k in keyframes)
    if len(keys) < 2 or previous_actor is None:
        return False
    if not len(previous_actor.dof_names) or not len(previous_actor.torque_names):
        return False
    return covers_every_frame(previous_actor.frames, keys[0], keys[-1])


def warm_request(capture, actor_name, frame, capture_path, previous_path, output_path, mu=None,
                 force_rate=None, soft_ends=None):
    """The ``resolve`` request of a correction at ``frame``, and its :class:`Segment`.

    Parameters
    ----------
    capture : dict
        The capture document (every frame) the request's ``capture_path`` holds.
    actor_name : str
    frame : int
        Clip frame of the correction (a drag, or a new or corrected keyframe).
    capture_path, previous_path, output_path : str
        Files of the request (the previous result is one actor's result document).
    mu, force_rate, soft_ends : float, optional
        The Solver panel's friction, force-rate weight and soft-contact-ends length
        (``reconstruct --mu``, ``--force-rate``, ``--soft-ends``): a re-solve uses the
        physics of the solve it corrects.

    Returns
    -------
    request : dict
        For :class:`..jobs.ServerJob`: ``frames`` are the segment's keyframes;
        a keyframe at ``frame`` has its pose fitted again (``refit_keys``).
    segment : Segment

    Raises
    ------
    RefineError
        No such actor, or ``frame`` outside the keyframes.
    """
    actor = next((a for a in capture["actors"] if a["name"] == actor_name), None)
    if actor is None:
        raise RefineError(f"the capture has no actor '{actor_name}'")
    segment = segment_for_frame(actor["keyframes"], frame)
    keys = {int(k) for k in actor["keyframes"]}
    request = {"op": "resolve", "capture": capture_path, "previous": previous_path,
               "output": output_path, "frames": [segment.lo, segment.hi],
               "refit_keys": [int(frame)] if int(frame) in keys else []}
    if mu is not None and mu > 0:
        request["mu"] = float(mu)
    if force_rate is not None:
        request["force_rate"] = float(force_rate)
    if soft_ends is not None:
        request["soft_ends"] = float(soft_ends)
    return request, segment


# ---------------------------------------------------------------- capture of a segment

def _pose_dict(R, t):
    return {"R": np.asarray(R, float).tolist(), "t": np.asarray(t, float).tolist()}


def _segment_camera(capture_camera, result_camera, lo, hi):
    cam = copy.deepcopy(capture_camera or {})
    ext = cam.get("extrinsics")
    if result_camera is not None and cam.get("focal_px") is None \
            and result_camera.focal_px is not None and not cam.get("focal_px_per_frame"):
        cam["focal_px"] = float(result_camera.focal_px)
        cam["principal_px"] = [float(v) for v in result_camera.principal_px]
    if ext is None:
        # Unknown static pose: the previous solve chose the world frame; keep it.
        if result_camera is None or result_camera.extrinsics is None:
            raise RefineError("the camera pose is unknown and there is no previous result camera: "
                              "solve the whole clip first (Interpolate)")
        rext = result_camera.extrinsics
        if formats.STATIC in rext:
            cam["extrinsics"] = {"static": _pose_dict(*rext[formats.STATIC])}
        elif all(f in rext for f in range(lo, hi + 1)):
            cam["extrinsics"] = {str(f): _pose_dict(*rext[f]) for f in range(lo, hi + 1)}
        else:
            nearest = min(rext, key=lambda f: abs(int(f) - lo))
            cam["extrinsics"] = {"static": _pose_dict(*rext[nearest])}
    elif "static" not in ext:
        cam["extrinsics"] = {k: v for k, v in ext.items() if lo <= int(k) <= hi}
    per_frame = cam.get("focal_px_per_frame")
    if per_frame:
        cam["focal_px_per_frame"] = {k: v for k, v in per_frame.items() if lo <= int(k) <= hi}
    return cam


def slice_capture(capture, actor_name, segment, result_camera=None, limit_frames=True):
    """One actor's capture limited to ``segment.lo..segment.hi``.

    Parameters
    ----------
    capture : dict
        A valid capture document (as :func:`capture_io.export_capture` returns).
    actor_name : str
    segment : Segment
    result_camera : solvers.formats.Camera, optional
        The previous result's camera: used for a camera whose pose (or focal
        length) the capture leaves unknown, so the segment's world frame is
        the previous one.
    limit_frames : bool
        False: keep every frame (and keyframe), only fix the camera: a key-pose
        re-solve then sees all keyframes, so its skeleton matches the previous
        one, and only the segment's poses are merged.

    Returns
    -------
    dict
        A capture document (not yet validated).

    Raises
    ------
    RefineError
        No such actor, or no camera to fix the world frame with.
    """
    actor = next((a for a in capture["actors"] if a["name"] == actor_name), None)
    if actor is None:
        raise RefineError(f"the capture has no actor '{actor_name}'")
    lo, hi = segment.lo, segment.hi
    if not limit_frames:
        lo, hi = int(capture["video"]["frame_start"]), int(capture["video"]["frame_end"])
    inside = lambda f: lo <= int(f) <= hi  # noqa: E731
    contacts = []
    for c in actor.get("contacts") or []:
        start, end = max(int(c["start"]), lo), min(int(c["end"]), hi)
        if start <= end:
            contacts.append(dict(copy.deepcopy(c), start=start, end=end))
    part = dict(copy.deepcopy(actor))
    part.update({
        "keyframes": [k for k in actor["keyframes"] if inside(k)],
        "observations": [copy.deepcopy(o) for o in actor.get("observations") or []
                         if inside(o["frame"])],
        "bone_directions": {k: copy.deepcopy(v) for k, v in
                            (actor.get("bone_directions") or {}).items() if inside(k)},
        "contacts": contacts,
    })
    doc = {k: copy.deepcopy(v) for k, v in capture.items() if k not in ("video", "camera", "actors")}
    doc["video"] = dict(capture["video"], frame_start=lo, frame_end=hi)
    doc["camera"] = _segment_camera(capture.get("camera"), result_camera, lo, hi)
    doc["actors"] = [part]
    return doc


# ---------------------------------------------------------------- merging

def _take(values, order):
    return np.asarray(values)[order]


def merge_segment(previous, segment_result, actor_name, segment):
    """The previous result of ``actor_name`` with ``segment``'s frames re-solved.

    Parameters
    ----------
    previous, segment_result : solvers.formats.Result
    actor_name : str
    segment : Segment

    Returns
    -------
    result : solvers.formats.Result
        One actor; the previous camera, bone lengths and mass (the armature
        keeps its bones), frames outside the segment unchanged.
    notes : list of (str, str)
        ``(level, text)`` for the user.

    Raises
    ------
    RefineError
        An actor is missing, or the segment result has no frame to take.
    """
    try:
        old = previous.actor(actor_name)
        new = segment_result.actor(actor_name)
    except KeyError as err:
        raise RefineError(str(err).strip("'\"")) from None
    notes = []
    keep_old = ~segment.replaces(old.frames)
    take_new = segment.replaces(new.frames)
    if not take_new.any():
        raise RefineError(f"the re-solved segment has no frame in {segment.label}")
    frames = np.concatenate([old.frames[keep_old], new.frames[take_new]])
    order = np.argsort(frames, kind="stable")
    frames = frames[order]
    if np.any(np.diff(frames) == 0):
        raise RefineError(f"internal error: frames repeat after merging {segment.label}")

    def cat(a, b):
        return _take(np.concatenate([np.asarray(a)[keep_old], np.asarray(b)[take_new]]), order)

    def named(old_names, old_values, new_names, new_values, what):
        if list(old_names) == list(new_names):
            return list(old_names), cat(old_values, new_values)
        if list(old_names) and list(new_names):
            notes.append(("WARNING", f"{actor_name}: the re-solved {what} differ from the previous "
                          f"ones; {what} are left out of the merged result"))
        return [], np.zeros((len(frames), 0))

    dof_names, dof_values = named(old.dof_names, old.dof_values, new.dof_names, new.dof_values, "dofs")
    torque_names, torque_values = named(old.torque_names, old.torque_values, new.torque_names,
                                        new.torque_values, "torques")
    contacts = {}
    for c, from_segment in [(c, False) for c in old.contact_forces] + \
                           [(c, True) for c in new.contact_forces]:
        m = segment.replaces(c.frames)
        m = m if from_segment else ~m
        if m.any():
            contacts.setdefault(c.point, []).append((c.frames[m], c.position[m], c.force[m]))
    merged_contacts = []
    for point in names.POINTS:
        if point not in contacts:
            continue
        f = np.concatenate([p[0] for p in contacts[point]])
        o = np.argsort(f, kind="stable")
        merged_contacts.append(formats.ContactForce(
            point, f[o], np.concatenate([p[1] for p in contacts[point]])[o],
            np.concatenate([p[2] for p in contacts[point]])[o]))

    whole = set(np.asarray(old.frames).tolist()) <= set(np.asarray(new.frames).tolist())
    # a warm re-solve (``solvers serve``) returns the whole motion, its diagnostics already
    # merged by the solver (drifts per segment, force spikes by frame); a sliced one, the segment
    diagnostics = dict(new.diagnostics if whole else old.diagnostics)
    per_old = old.diagnostics.get("reprojection_px_per_frame")
    per_new = new.diagnostics.get("reprojection_px_per_frame")
    if (isinstance(per_old, list) and isinstance(per_new, list)
            and len(per_old) == len(old.frames) and len(per_new) == len(new.frames)):
        per = cat(np.array(per_old, dtype=float), np.array(per_new, dtype=float))
        diagnostics["reprojection_px_per_frame"] = per.tolist()
        finite = per[np.isfinite(per)]
        if finite.size:
            diagnostics["reprojection_px_mean"] = float(finite.mean())
    else:
        diagnostics.pop("reprojection_px_per_frame", None)
    # the per-segment entries (iterations, the acceleration weight a loosened segment keeps)
    # of the re-solved span come from the re-solve
    def span(d):
        fr = d.get("frames") if isinstance(d, dict) else None
        return fr if isinstance(fr, list) and len(fr) == 2 else None

    inside = [d for d in (new.diagnostics.get("segments") or [])
              if span(d) and segment.lo <= span(d)[0] and span(d)[1] <= segment.hi]
    if inside and not whole:
        kept = [d for d in (old.diagnostics.get("segments") or [])
                if span(d) and not (segment.lo <= span(d)[0] and span(d)[1] <= segment.hi)]
        diagnostics["segments"] = sorted(kept + inside, key=lambda d: span(d)[0])
        # so do the segments whose motion the images do not show
        far_kept = [d for d in (old.diagnostics.get("image_disagreement") or [])
                    if span(d) and not (segment.lo <= span(d)[0] and span(d)[1] <= segment.hi)]
        far_new = [d for d in (new.diagnostics.get("image_disagreement") or []) if span(d)]
        if far_kept or far_new or "image_disagreement" in old.diagnostics:
            diagnostics["image_disagreement"] = sorted(far_kept + far_new, key=lambda d: span(d)[0])
    diagnostics["status"] = new.diagnostics.get("status", formats.CONVERGED)
    diagnostics["message"] = f"{segment.label} re-solved" + (
        f"; {new.diagnostics['message']}" if new.diagnostics.get("message") else "")
    if not whole:
        timings = dict(diagnostics.get("timings_s") or {})
        for k, v in (new.diagnostics.get("timings_s") or {}).items():
            if isinstance(v, (int, float)):
                timings[f"refine_{k}"] = v
        diagnostics["timings_s"] = timings

    lengths_old = np.array([old.bone_lengths_m.get(b, np.nan) for b in names.BONES])
    lengths_new = np.array([new.bone_lengths_m.get(b, np.nan) for b in names.BONES])
    diff = np.abs(lengths_new - lengths_old)
    change = float(np.nanmax(diff)) if np.isfinite(diff).any() else 0.0
    if change > 0.01:
        notes.append(("WARNING", f"{actor_name}: the segment's bone lengths differ by up to "
                      f"{100 * change:.1f} cm from the whole solve's; the armature keeps the "
                      "previous lengths (re-solve everything to update them)"))

    actor = formats.ActorResult(
        name=old.name, frames=frames,
        joints_world=cat(old.joints_world, new.joints_world),
        root_position=cat(old.root_position, new.root_position),
        root_quaternion_wxyz=cat(old.root_quaternion_wxyz, new.root_quaternion_wxyz),
        mass_kg=old.mass_kg, bone_lengths_m=dict(old.bone_lengths_m),
        dof_names=dof_names, dof_values=dof_values,
        torque_names=torque_names, torque_values=torque_values,
        contact_forces=merged_contacts, diagnostics=diagnostics, extra=dict(old.extra))
    camera = previous.camera
    if camera.is_moving:
        # poses of the new frames come from the segment's camera when the old one lacks them
        extrinsics = dict(camera.extrinsics)
        for f in frames:
            if int(f) not in extrinsics:
                extrinsics[int(f)] = segment_result.camera.pose(int(f))
        camera = formats.Camera(camera.focal_px, camera.principal_px, extrinsics,
                                camera.focal_px_per_frame, dict(camera.extra))
    return formats.Result(camera, [actor], dict(previous.extra)), notes


# ---------------------------------------------------------------- review

def project_frame(camera, frame, points):
    """Project world points at ``frame`` with a result camera.

    Parameters
    ----------
    camera : solvers.formats.Camera
    frame : int
    points : array_like, shape (N, 3)

    Returns
    -------
    uv : ndarray, shape (N, 2)
        Capture pixels (top-left origin, undistorted).
    depth : ndarray, shape (N,)
        Camera depth (m); points with depth <= 0 are behind the camera.
    None when the camera has no pose or focal length at ``frame``.
    """
    try:
        pose = camera.pose(frame)
    except KeyError:
        return None
    focal = camera.focal(frame)
    if pose is None or focal is None:
        return None
    R, t = pose
    x = np.asarray(points, float) @ np.asarray(R).T + np.asarray(t)
    z = x[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = focal * x[:, :2] / z[:, None] + np.asarray(camera.principal_px)
    return uv, z


@dataclass
class ReprojectionErrors:
    """Distance between the reprojected joints and the 2D observations.

    Attributes
    ----------
    frames : ndarray of int, shape (F,)
        The result's frames.
    per_frame : ndarray, shape (F,)
        Mean over the points observed at the frame (px); NaN where none is.
    worst_point : list of str
        Per frame, the point farthest from its observation ("" where none).
    worst_point_px : ndarray, shape (F,)
    """

    frames: np.ndarray
    per_frame: np.ndarray
    worst_point: list
    worst_point_px: np.ndarray

    @property
    def observed(self):
        """Mask of the frames with at least one observation."""
        return np.isfinite(self.per_frame)

    @property
    def mean(self):
        """Mean of the per-frame values (px), NaN when nothing is observed."""
        v = self.per_frame[self.observed]
        return float(v.mean()) if v.size else float("nan")

    @property
    def max(self):
        """Largest per-frame value (px), NaN when nothing is observed."""
        v = self.per_frame[self.observed]
        return float(v.max()) if v.size else float("nan")

    @property
    def worst_frame(self):
        """The frame of the largest per-frame value, or None."""
        if not self.observed.any():
            return None
        return int(self.frames[int(np.nanargmax(self.per_frame))])

    def worst_frames(self, n=5):
        """The ``n`` frames of largest error, worst first: list of (frame, px)."""
        idx = np.flatnonzero(self.observed)
        idx = idx[np.argsort(-self.per_frame[idx], kind="stable")][:n]
        return [(int(self.frames[i]), float(self.per_frame[i])) for i in idx]


def reprojection_errors(actor, camera, observations):
    """Per-frame reprojection error of one actor's result.

    Parameters
    ----------
    actor : solvers.formats.ActorResult
    camera : solvers.formats.Camera
    observations : list of dict
        The capture's observations of that actor (``point``, ``frame``, ``uv``).

    Returns
    -------
    ReprojectionErrors
    """
    frames = np.asarray(actor.frames)
    index = {int(f): i for i, f in enumerate(frames)}
    by_frame = {}
    for o in observations:
        i = index.get(int(o["frame"]))
        if i is not None:
            by_frame.setdefault(i, []).append((names.POINT_INDEX[o["point"]], o["uv"]))
    per_frame = np.full(len(frames), np.nan)
    worst_px = np.full(len(frames), np.nan)
    worst = [""] * len(frames)
    for i, obs in by_frame.items():
        seen = project_frame(camera, int(frames[i]), actor.joints_world[i])
        if seen is None:
            continue
        uv, depth = seen
        j = np.array([p for p, _ in obs])
        target = np.array([u for _, u in obs], float)
        ok = depth[j] > 0
        if not ok.any():
            continue
        err = np.linalg.norm(uv[j[ok]] - target[ok], axis=1)
        per_frame[i] = float(err.mean())
        k = int(np.argmax(err))
        worst[i] = names.POINTS[int(j[ok][k])]
        worst_px[i] = float(err[k])
    return ReprojectionErrors(frames, per_frame, worst, worst_px)
