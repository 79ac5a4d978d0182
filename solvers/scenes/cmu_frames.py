"""Single frames of CMU motion-capture clips: points for the pose prior, moments for a benchmark.

The CMU Graphics Lab database (free for all uses) in the BVH conversion of
``una-dinosauria/cmu-mocap`` (the conversion of ``shared/evaldata``'s 01_01) is
reachable here only a few frames at a time, so what is kept of it are text
files of sampled frames, not clips.  A directory of them holds:

* ``offsets_*.txt``: ``clip path <TAB> the 114 numbers of its header's 38
  OFFSET lines`` (a subject's clips share one skeleton, so one row per subject
  serves all its clips; a row names the clip it came from);
* ``frames_*.txt`` (the pose prior's samples): ``clip path <TAB> character
  offset <TAB> one frame's 96 channel values``, the first complete frame line
  after that offset of the clip;
* ``clips_*.txt`` (the benchmark's moments): ``clip path <TAB> offset <TAB>
  frame <TAB> the next frame``, eight rows per clip at 15, 25, ..., 85 % of it.

The hierarchy (joint names, channel order) is every CMU conversion's; it is
read from a template BVH of the same conversion and given each subject's
offsets.  How this machine's files were gathered, and what was measured with
them: ``docs/design/keyframes.md``, "Session 9".
"""

from pathlib import Path

import numpy as np

from .. import names
from ..skeleton import default_sole_heights, standing_height
from .evaldata import CMU_UNIT_M, BvhError, _handedness_fix, bvh_points, parse_bvh_text
from .motions import Motion, measured_lengths, symmetric_lengths

__all__ = ["subject_of", "frames_points", "load_samples", "load_moments", "EXCLUDED_SUBJECTS"]

# The benchmarks' CMU clip is subject 1's (01_01): never a sample.
EXCLUDED_SUBJECTS = (1,)
N_CHANNELS = 96
N_OFFSET_VALUES = 114
CMU_FPS = 120.0
# Channel columns (start, stop) of the legs from the hip to the ankle and of
# the arms from the shoulder to the elbow.  A limb whose every value is
# exactly 0 was not captured in that trial (whole legs of subjects 13, 28, 30
# and 79, the arms of 87_02): it is not a pose.
_LIMB_COLUMNS = ((9, 18), (24, 33), (57, 63), (78, 84))
_P = names.POINT_INDEX
# A moment's foot point is on the ground within this height of its sole (m)
# and below this speed between its two frames (m/s): the recording loaders'
# thresholds (evaldata.detect_ground_contacts).  Below STANCE_SPEED_MPS a
# point is taken as resting on the floor when the floor is fitted.
CONTACT_HEIGHT_M = 0.05
CONTACT_SPEED_MPS = 0.5
STANCE_SPEED_MPS = 0.3
# A floor is fitted as a plane only under toes spread this much across (m) and
# when it tilts less than this (degrees): more is a fit to too few points.
FLOOR_SPREAD_M = 0.3
FLOOR_TILT_MAX_DEG = 3.0
# Slow toes this far above the lowest are on something else (a step, a
# platform: one clip climbs 46 cm), not on the floor (m).
FLOOR_LEVEL_BAND_M = 0.08


def subject_of(path):
    """The CMU subject number of a clip path such as ``013/13_07.bvh``."""
    return int(Path(path).name.split("_")[0])


def _rows(directory, pattern, n_groups, n_values):
    """``(leading fields, [arrays of n_values])`` of each row of the matching files."""
    for f in sorted(Path(directory).glob(pattern)):
        for number, line in enumerate(f.read_text().splitlines(), 1):
            if not line.strip():
                continue
            fields = line.split("\t")
            groups = [g.split() for g in fields[-n_groups:]]
            if len(fields) <= n_groups or any(len(g) != n_values for g in groups):
                raise ValueError(f"{f}:{number}: expected the clip path, then {n_groups} tab-separated "
                                 f"group(s) of {n_values} values, got {[len(g) for g in groups]}")
            yield fields[:-n_groups], [np.array([float(v) for v in g]) for g in groups]


def _template_joints(template):
    """The CMU hierarchy of ``template`` (parsed joints, their OFFSETs in file order)."""
    head = Path(template).read_text().partition("MOTION")[0]
    try:
        joints, _, _ = parse_bvh_text(f"{head}MOTION\nFrames: 1\nFrame Time: {1 / CMU_FPS!r}\n"
                                      + " ".join(["0"] * N_CHANNELS) + "\n", str(template))
    except BvhError:
        joints = []
    if 3 * len(joints) != N_OFFSET_VALUES:
        raise ValueError(f"{template}: not a BVH of the CMU conversion (38 joints and end sites, "
                         f"{N_CHANNELS} channels)")
    return joints


def _offsets(directory):
    return {subject_of(key[0]): values[0] for key, values in _rows(directory, "offsets_*.txt", 1, N_OFFSET_VALUES)}


def frames_points(joints, offsets, frames, source="CMU"):
    """Points (n, 18, 3) (Z up, m) of CMU frames (n, 96) of a skeleton with these offsets.

    ``joints`` is the template's hierarchy (:func:`_template_joints`; the
    parser lists joints and end sites in the order of their OFFSET lines),
    ``offsets`` the subject's 114 OFFSET numbers in that order.
    """
    offsets = np.asarray(offsets, float).reshape(-1, 3)
    subject = [dict(j, offset=o) for j, o in zip(joints, offsets)]
    return bvh_points(subject, np.atleast_2d(frames), CMU_UNIT_M, source)[0]


def _uncaptured(values):
    return any(np.all(values[a:b] == 0.0) for a, b in _LIMB_COLUMNS)


def load_samples(directory, template):
    """The pose prior's samples: ``(clip paths, points (N, 18, 3), dropped clip paths)``.

    Subject 1 is left out; a frame with a limb never captured is dropped.
    Raises ValueError naming the file and line of a malformed row, or a
    subject without an offsets row.
    """
    joints = _template_joints(template)
    offsets = _offsets(directory)
    paths, points, dropped = [], [], []
    for (path, _offset), (values,) in _rows(directory, "frames_*.txt", 1, N_CHANNELS):
        subject = subject_of(path)
        if subject in EXCLUDED_SUBJECTS:
            continue
        if _uncaptured(values):
            dropped.append(path)
            continue
        if subject not in offsets:
            raise ValueError(f"{directory}: no offsets row for subject {subject} ({path})")
        paths.append(path)
        points.append(frames_points(joints, offsets[subject], values, path)[0])
    return paths, np.array(points).reshape(-1, len(names.POINTS), 3), dropped


def _floor(Pa, Pb, toe_sole):
    """``(rotation (3, 3), height)`` that put the floor under the slow toes at ``z = 0``.

    Some clips' floors tilt (one rises 5 cm over a 5.5 m walk), so a plane is
    fitted to the slow toe points' soles where they spread (a standard deviation
    of :data:`FLOOR_SPREAD_M`; along one line of steps, only the slope along it)
    and it tilts less than :data:`FLOOR_TILT_MAX_DEG`; else the floor is level at
    their median height (at the lowest toe when no toe is slow).  Only the toes
    within :data:`FLOOR_LEVEL_BAND_M` of the lowest slow one count.
    """
    pts = np.concatenate([Pa[:, _P[p]][np.linalg.norm(Pb[:, _P[p]] - Pa[:, _P[p]], axis=-1) * CMU_FPS
                                       < STANCE_SPEED_MPS] for p in ("toe.L", "toe.R")])
    pts = pts - np.array([0.0, 0.0, toe_sole])
    # the floor is the lowest level the toes rest on, not a step or a platform
    pts = pts[pts[:, 2] < pts[:, 2].min() + FLOOR_LEVEL_BAND_M] if len(pts) else pts
    if len(pts) < 3:
        pts = np.concatenate([Pa[:, _P["toe.L"]], Pa[:, _P["toe.R"]]]) - np.array([0.0, 0.0, toe_sole])
        return np.eye(3), float(pts[:, 2].min())
    xy = pts[:, :2] - pts[:, :2].mean(0)
    _, spread, Vt = np.linalg.svd(xy, full_matrices=False)
    spread = spread / np.sqrt(len(pts))
    if spread[0] < FLOOR_SPREAD_M:
        return np.eye(3), float(np.median(pts[:, 2]))
    # along a line of steps only the slope along it is known: none across it
    axes = Vt if spread[1] >= FLOOR_SPREAD_M else Vt[:1]
    coef, *_ = np.linalg.lstsq(np.c_[xy @ axes.T, np.ones(len(pts))], pts[:, 2], rcond=None)
    a, b = coef[:-1] @ axes
    c = float(coef[-1] - np.array([a, b]) @ pts[:, :2].mean(0))
    if np.degrees(np.arctan(np.hypot(a, b))) > FLOOR_TILT_MAX_DEG:
        return np.eye(3), float(np.median(pts[:, 2]))
    n = np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1.0)
    axis = np.cross(n, [0.0, 0.0, 1.0])
    sin, cos = np.linalg.norm(axis), n[2]
    if sin < 1e-12:
        return np.eye(3), float(c)
    k = axis / sin
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R = np.eye(3) + sin * K + (1.0 - cos) * K @ K
    return R, float((R @ np.array([0.0, 0.0, c]))[2])


def _moment_motion(path, Pa, Pb):
    """A 15-frame Motion of 8 moments (odd frames) with midpoints between them.

    The moments are about half a second apart, so no foot may stay put from one
    to the next: the midpoint frames have no contact, and every contact is one
    moment long.  The floor is fitted under the slow toes (:func:`_floor`); the
    heel's sole height is the ankle's height above it where a foot is flat (both
    its points slow), else the default.  A foot point touches the ground within
    :data:`CONTACT_HEIGHT_M` of its sole and below :data:`CONTACT_SPEED_MPS`
    between its moment's two frames (the recording loaders' thresholds).
    """
    both, mirrored = _handedness_fix(np.concatenate([Pa, Pb]))
    lengths = measured_lengths(both[:len(Pa)]).mean(axis=0)
    sym = symmetric_lengths(lengths)
    sole = default_sole_heights(standing_height(sym, default_sole_heights(1.75)["ankle"]))
    R, h = _floor(both[:len(Pa)], both[len(Pa):], sole["toe"])
    both = both @ R.T - np.array([0.0, 0.0, h])
    Pa, Pb = both[:len(Pa)], both[len(Pa):]
    speed = {p: np.linalg.norm(Pb[:, _P[p]] - Pa[:, _P[p]], axis=-1) * CMU_FPS for p in names.FOOT_CONTACT_POINTS}
    flat = [Pa[k, _P[f"ankle.{x}"], 2] for x in "LR" for k in range(len(Pa))
            if speed[f"ankle.{x}"][k] < STANCE_SPEED_MPS and speed[f"toe.{x}"][k] < STANCE_SPEED_MPS
            and Pa[k, _P[f"toe.{x}"], 2] < sole["toe"] + 0.02]
    if flat:
        sole = {"ankle": float(np.median(flat)), "toe": sole["toe"]}
    F = 2 * len(Pa) - 1
    P = np.zeros((F, len(names.POINTS), 3))
    P[0::2] = Pa
    P[1::2] = 0.5 * (Pa[:-1] + Pa[1:])
    contacts = {}
    for p in names.FOOT_CONTACT_POINTS:
        c = np.zeros(F, bool)
        c[0::2] = ((Pa[:, _P[p], 2] - sole["ankle" if p.startswith("ankle") else "toe"] < CONTACT_HEIGHT_M)
                   & (speed[p] < CONTACT_SPEED_MPS))
        contacts[p] = c
    height = standing_height(sym, sole["ankle"])
    return Motion(Path(path).stem, 2.0, P, None, lengths, sole, contacts, 70.0, float(height), 1,
                  {"source": path, "format": "cmu moments", "mirrored": mirrored,
                   "floor_tilt_deg": float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))})


def load_moments(directory, template):
    """The benchmark's clips: ``([Motion], [skipped clip paths])``, in path order.

    One Motion per clip of ``clips_*.txt``, of 15 frames: the clip's 8 moments
    at frames 1, 3, ..., 15 and midpoints between them (see
    :func:`_moment_motion`), so 8 keyframes evenly spaced over it are the
    moments.  A clip with a limb never captured at one of its moments is
    skipped.  Raises ValueError for a malformed row, or a clip without 8
    moments or without an offsets row.
    """
    joints = _template_joints(template)
    offsets = _offsets(directory)
    clips, skipped = {}, []
    for (path, offset), (a, b) in _rows(directory, "clips_*.txt", 2, N_CHANNELS):
        if _uncaptured(a) or _uncaptured(b):
            skipped.append(path)
        clips.setdefault(path, []).append((int(offset), a, b))
    skipped = sorted(set(skipped))
    out = []
    for path in sorted(set(clips) - set(skipped)):
        rows = sorted(clips[path], key=lambda r: r[0])
        subject = subject_of(path)
        if len(rows) != 8 or subject not in offsets:
            raise ValueError(f"{directory}: {path} needs 8 moments and an offsets row "
                             f"(has {len(rows)}{'' if subject in offsets else ', no offsets'})")
        P = frames_points(joints, offsets[subject], np.stack([r[1] for r in rows] + [r[2] for r in rows]), path)
        out.append(_moment_motion(path, P[:8], P[8:]))
    return out, skipped
