"""Edits of a movie clip's annotation: actors, keyframes, point markers,
bone-direction hints and contacts.

The operators call these functions; each checks its input first and raises
:class:`AnnotationError` (one line naming the problem and the fix) before it
changes anything, so a refused edit leaves the clip as it was.

Storage (all of it saved in the .blend):

* an actor is ``clip.videomocap.actors[i]`` plus the clip's tracking object of
  the same name; its tracks are named by the skeleton's points;
* a point placed at a frame is a keyed, enabled marker of that track at that
  frame; a point marked occluded is a keyed, *disabled* (muted) marker;
  no marker at the frame means "not annotated";
* keyframes, their bone hints and the contacts are properties of the actor.

Frames here are the clip's own frame numbers (first frame 1, as the capture
format); :func:`current_clip_frame` converts the scene's current frame.
"""

from ..solvers import names
from ..solvers.skeleton import SHOE_LIFT_M, default_sole_heights
from . import conversions as conv
from .capture_io import tracking_object

NAME_MAX_BYTES = 63  # Blender's name length (tracking objects, ID names)


class AnnotationError(ValueError):
    """An annotation edit was refused; ``str()`` says what is wrong and how to fix it."""


# ---------------------------------------------------------------- frames

def clip_frame_count(clip):
    """Number of frames of ``clip`` (clip frames run 1..count)."""
    return int(clip.frame_duration)


def current_clip_frame(scene, clip):
    """The scene's current frame as a clip frame number (may be outside the clip)."""
    return conv.scene_to_clip_frame(clip, scene.frame_current)


def check_frame(clip, frame, what="keyframe"):
    """Raise AnnotationError unless ``frame`` is a frame of ``clip``."""
    n = clip_frame_count(clip)
    if not 1 <= int(frame) <= n:
        raise AnnotationError(f"{what} {int(frame)} is outside clip '{clip.name}' (frames 1..{n}): "
                              "go to a frame of the clip")
    return int(frame)


# ---------------------------------------------------------------- actors

def active_actor(clip):
    """The active actor of ``clip`` or None."""
    data = clip.videomocap
    i = data.active_actor_index
    return data.actors[i] if 0 <= i < len(data.actors) else None


def require_actor(clip):
    """``(actor, tracking object)`` of the active actor; AnnotationError when
    there is none or its tracking object is missing."""
    actor = active_actor(clip)
    if actor is None:
        raise AnnotationError(f"clip '{clip.name}' has no actor: add one in VideoMocap > Actors")
    obj = tracking_object(clip, actor.name)
    if obj is None:
        raise AnnotationError(f"actor '{actor.name}' has no tracking object of that name: "
                              "rename the actor or the tracking object")
    return actor, obj


def _check_new_name(clip, name, current=None):
    name = (name or "").strip()
    if not name:
        raise AnnotationError("the actor's name is empty: type a name")
    if len(name.encode("utf-8")) > NAME_MAX_BYTES:
        raise AnnotationError(f"the name '{name}' is longer than {NAME_MAX_BYTES} bytes: "
                              "shorten it")
    if name == current:
        return name
    if any(o.name == name for o in clip.tracking.objects) or \
            any(a.name == name for a in clip.videomocap.actors):
        raise AnnotationError(f"clip '{clip.name}' already has a tracking object or actor "
                              f"named '{name}': choose another name")
    return name


def add_actor(clip, name="", mass_kg=None, height_m=None):
    """Add an actor. With ``name``: a new tracking object of that name. Without:
    the active tracking object when it is no actor's yet (and not the camera),
    else a new tracking object "Actor". Returns the actor (made active)."""
    actors = clip.videomocap.actors
    if mass_kg is not None and not mass_kg > 0:
        raise AnnotationError(f"mass {mass_kg:g} kg: the mass must be positive")
    if height_m is not None and height_m < 0:
        raise AnnotationError(f"height {height_m:g} m: the height must be positive (0 = unknown)")
    taken = {a.name for a in actors}
    if name:
        name = _check_new_name(clip, name)
        obj = clip.tracking.objects.new(name)
    else:
        obj = clip.tracking.objects.active
        if obj is None or obj.is_camera or obj.name in taken:
            obj = clip.tracking.objects.new("Actor")
    clip.tracking.objects.active = obj
    actor = actors.add()
    actor.name = obj.name
    if mass_kg is not None:
        actor.mass_kg = mass_kg
    if height_m is not None:
        actor.height_m = height_m
    clip.videomocap.active_actor_index = len(actors) - 1
    return actor


def actor_soles(actor):
    """The heel and ball heights (m) the actor's settings say, ``{"ankle": m, "toe": m}``:
    a measured Heel / Ball Height, else the bare-foot default at the actor's height (at
    the skeleton's reference height while it is unknown) plus its Shoe Lift."""
    bare = default_sole_heights(actor.height_m) if actor.height_m > 0 else default_sole_heights()
    return {"ankle": actor.heel_height_m if actor.heel_height_m > 0 else bare["ankle"] + actor.heel_lift_m,
            "toe": actor.ball_height_m if actor.ball_height_m > 0 else bare["toe"] + actor.ball_lift_m}


def footwear_soles(footwear):
    """``(heel height, ball height, heel lift, ball lift)`` (m) for ``footwear``:
    "BARE" all 0 (the solve's bare-foot estimate); "SHOES" the heights 0 and the
    solvers' trainer's lift (``SHOE_LIFT_M``), which the solve adds to that
    estimate (at the actor's height when given, else at its solved size)."""
    if footwear == "BARE":
        return 0.0, 0.0, 0.0, 0.0
    if footwear != "SHOES":
        raise AnnotationError(f"unknown footwear {footwear!r}: expected BARE or SHOES")
    return 0.0, 0.0, SHOE_LIFT_M["ankle"], SHOE_LIFT_M["toe"]


def rename_actor(clip, actor, new_name):
    """Rename an actor and its tracking object together."""
    new_name = _check_new_name(clip, new_name, current=actor.name)
    obj = tracking_object(clip, actor.name)
    if obj is not None and obj.is_camera:
        raise AnnotationError(f"actor '{actor.name}' is the camera's tracking object: "
                              "it cannot be renamed here")
    if obj is not None:
        obj.name = new_name
    actor.name = new_name
    return actor


def remove_actor(clip, index, delete_tracking_object=False):
    """Remove actor ``index``; with ``delete_tracking_object`` its tracking
    object and tracks go too (never the camera's)."""
    actors = clip.videomocap.actors
    if not 0 <= index < len(actors):
        raise AnnotationError(f"clip '{clip.name}' has no actor number {index + 1}")
    obj = tracking_object(clip, actors[index].name)
    if delete_tracking_object and obj is not None and not obj.is_camera:
        clip.tracking.objects.remove(obj)
    actors.remove(index)
    clip.videomocap.active_actor_index = max(0, min(index, len(actors) - 1))


# ---------------------------------------------------------------- keyframes

def find_keyframe(actor, frame):
    """Index of ``frame`` in ``actor.keyframes`` or -1."""
    return next((i for i, k in enumerate(actor.keyframes) if k.frame == frame), -1)


def mark_keyframe(clip, actor, frame):
    """Make ``frame`` a keyframe of ``actor`` (kept sorted; made active).
    Returns ``(keyframe, created)``."""
    frame = check_frame(clip, frame)
    keys = actor.keyframes
    i = find_keyframe(actor, frame)
    if i >= 0:
        actor.active_keyframe_index = i
        return keys[i], False
    key = keys.add()
    key.frame = frame
    position = sum(1 for k in keys if k.frame < frame)
    keys.move(len(keys) - 1, position)
    actor.active_keyframe_index = position
    return keys[position], True


def unmark_keyframe(clip, actor, frame):
    """Remove keyframe ``frame`` and its bone hints (the markers stay).
    Returns the number of keyed markers left at that frame."""
    i = find_keyframe(actor, frame)
    if i < 0:
        raise AnnotationError(f"frame {frame} is not a keyframe of actor '{actor.name}'")
    actor.keyframes.remove(i)
    actor.active_keyframe_index = max(0, min(i, len(actor.keyframes) - 1))
    obj = tracking_object(clip, actor.name)
    return sum(1 for p in names.POINTS if marker_at(obj, p, frame) is not None) if obj else 0


def require_keyframe(clip, actor, frame):
    """The keyframe at ``frame``; AnnotationError when it is not one."""
    frame = check_frame(clip, frame, "frame")
    i = find_keyframe(actor, frame)
    if i < 0:
        raise AnnotationError(f"frame {frame} is not a keyframe of actor '{actor.name}': "
                              "mark it first (VideoMocap > Keyframes)")
    return actor.keyframes[i]


# ---------------------------------------------------------------- points

def check_point(point, what="point"):
    """Raise AnnotationError unless ``point`` is one of the skeleton's points."""
    if point not in names.POINT_INDEX:
        raise AnnotationError(f"unknown {what} '{point}': use one of {', '.join(names.POINTS)}")
    return point


def marker_at(obj, point, frame):
    """The marker of ``point``'s track exactly at ``frame`` (enabled or not), or None."""
    track = obj.tracks.get(point) if obj is not None else None
    return track.markers.find_frame(frame, exact=True) if track is not None else None


def point_state(obj, point, frame):
    """``"placed"`` (keyed, enabled), ``"tracked"`` (enabled, from the tracker),
    ``"occluded"`` (disabled marker) or ``"missing"`` (no marker) at ``frame``."""
    m = marker_at(obj, point, frame)
    if m is None:
        return "missing"
    if m.mute:
        return "occluded"
    return "placed" if m.is_keyed else "tracked"


def point_positions(obj, frame, with_offset=True):
    """``{point: (x, y)}`` marker coordinates (normalised, bottom-left origin)
    of the enabled markers exactly at ``frame``."""
    out = {}
    if obj is None:
        return out
    for track in obj.tracks:
        if track.name not in names.POINT_INDEX:
            continue
        m = track.markers.find_frame(frame, exact=True)
        if m is not None and not m.mute:
            ox, oy = track.offset if with_offset else (0.0, 0.0)
            out[track.name] = (m.co[0] + ox, m.co[1] + oy)
    return out


def place_point(clip, obj, point, frame, co):
    """Put ``point``'s keyed, enabled marker at ``co`` (normalised marker
    coordinates, inside the frame) at ``frame``; the track is created when
    missing and made active and selected. Returns the track."""
    check_point(point)
    frame = check_frame(clip, frame, "frame")
    x, y = float(co[0]), float(co[1])
    if not (0.0 <= x <= 1.0 and 0.0 <= y <= 1.0):
        raise AnnotationError(f"{point}: position ({x:.3f}, {y:.3f}) is outside the frame: "
                              "click inside the image")
    track = obj.tracks.get(point)
    if track is None:
        track = obj.tracks.new(name=point, frame=frame)
    ox, oy = track.offset
    m = track.markers.insert_frame(frame, co=(x - ox, y - oy))
    m.mute = False
    m.is_keyed = True
    for t in obj.tracks:
        t.select = False
    track.select = True
    obj.tracks.active = track
    return track


def occlude_point(clip, obj, point, frame):
    """Mark ``point`` occluded (unobserved) at ``frame``: a disabled marker
    there when its track exists, so Blender shows it disabled too."""
    check_point(point)
    frame = check_frame(clip, frame, "frame")
    track = obj.tracks.get(point)
    if track is None:
        return None
    m = track.markers.find_frame(frame, exact=True)
    if m is None:
        prev = track.markers.find_frame(frame, exact=False)
        co = tuple(prev.co) if prev is not None else (0.5, 0.5)
        m = track.markers.insert_frame(frame, co=co)
    m.mute = True
    m.is_keyed = True
    return track


# ---------------------------------------------------------------- bone hints

def bone_of_selection(obj):
    """The bone the selected tracks designate: both its end points selected,
    or else the bone ending at the active track. AnnotationError otherwise."""
    selected = {t.name for t in obj.tracks if t.select and t.name in names.POINT_INDEX}
    for bone, (a, b) in names.BONE_ENDS.items():
        if selected == {a, b}:
            return bone
    active = obj.tracks.active
    if active is not None and active.name in names.POINT_INDEX:
        bone = names.POINT_BONE.get(active.name)
        if bone is None:
            raise AnnotationError(f"{active.name} is the root and ends no bone: select a bone's "
                                  "child point, or both its end points")
        return bone
    raise AnnotationError("no bone selected: select a bone's child point (or both its ends) in "
                          "the Clip Editor")


# The pelvis point is the midpoint of the hips: when one hip is nearer the
# camera than the pelvis the other is farther, or both are level with it.
_PELVIS_PAIR = {"pelvis.L": "pelvis.R", "pelvis.R": "pelvis.L"}
_PELVIS_OTHER = {"parent_closer": "child_closer", "child_closer": "parent_closer",
                 "parallel": "parallel"}


def set_bone_direction(clip, actor, frame, bone, direction):
    """Set (``direction`` one of ``names.BONE_DIRECTIONS``) or clear (None)
    the hint of ``bone`` at keyframe ``frame``. Setting one pelvis bone sets
    the other to the only consistent value. Returns ``(previous, also)``:
    the bone's previous hint and ``(bone, direction)`` of a hint set with it
    (or None)."""
    if bone not in names.BONE_INDEX:
        raise AnnotationError(f"unknown bone '{bone}': use one of {', '.join(names.BONES)}")
    if direction is not None and direction not in names.BONE_DIRECTIONS:
        raise AnnotationError(f"unknown direction '{direction}': use one of "
                              f"{', '.join(names.BONE_DIRECTIONS)}")
    key = require_keyframe(clip, actor, frame)
    previous = _set_hint(key, bone, direction)
    also = None
    other = _PELVIS_PAIR.get(bone)
    if other is not None and direction is not None:
        wanted = _PELVIS_OTHER[direction]
        if bone_direction(key, other) not in (None, wanted):
            _set_hint(key, other, wanted)
            also = (other, wanted)
    return previous, also


def _set_hint(key, bone, direction):
    hints = key.bone_directions
    i = next((j for j, h in enumerate(hints) if h.bone == bone), -1)
    previous = hints[i].direction if i >= 0 else None
    if direction is None:
        if i >= 0:
            hints.remove(i)
            key.active_bone_direction_index = max(0, min(i, len(hints) - 1))
        return previous
    if i < 0:
        hint = hints.add()
        hint.bone = bone
        i = len(hints) - 1
    hints[i].direction = direction
    key.active_bone_direction_index = i
    return previous


def bone_direction(key, bone):
    """The hint of ``bone`` at keyframe ``key`` or None."""
    return next((h.direction for h in key.bone_directions if h.bone == bone), None)


# ---------------------------------------------------------------- contacts

def check_contact(clip, kind, point, point_b, start, end):
    """Validate a contact as the capture format does; returns it normalised."""
    if kind not in names.CONTACT_KINDS:
        raise AnnotationError(f"unknown contact kind '{kind}': use one of "
                              f"{', '.join(names.CONTACT_KINDS)}")
    check_point(point, "contact point")
    if kind == "distance":
        check_point(point_b, "second contact point")
        if point_b == point:
            raise AnnotationError(f"a distance contact needs two different points, got {point} "
                                  "twice")
    elif kind == "ground" and point not in names.FOOT_CONTACT_POINTS:
        raise AnnotationError(f"a ground contact is a foot sole under one of "
                              f"{', '.join(names.FOOT_CONTACT_POINTS)}, not {point}: use kind "
                              "'fixed' for a hand or another point resting on something")
    check_frame(clip, start, "contact start")
    check_frame(clip, end, "contact end")
    if end < start:
        raise AnnotationError(f"contact end {end} is before its start {start}: the range is "
                              "start..end inclusive")
    return kind, point, point_b if kind == "distance" else None, int(start), int(end)


def add_contact(clip, actor, kind, point, point_b=None, start=1, end=1, proposed=False):
    """Append a validated contact to ``actor`` (made active). Returns it."""
    kind, point, point_b, start, end = check_contact(clip, kind, point, point_b, start, end)
    item = actor.contacts.add()
    item.kind = kind
    item.point = point
    if point_b is not None:
        item.point_b = point_b
    item.start, item.end = start, end
    item.is_proposed = bool(proposed)
    actor.active_contact_index = len(actor.contacts) - 1
    return item


def contact_problem(clip, contact):
    """Why a stored contact is invalid (a one-line message), or None."""
    try:
        check_contact(clip, contact.kind, contact.point, contact.point_b, contact.start,
                      contact.end)
    except AnnotationError as err:
        return str(err)
    return None
