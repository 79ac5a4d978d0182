"""Annotation operators: actors, keyframes, bone-direction hints and contacts.

All need a movie clip (the Clip Editor's, else the scene's active clip) and
edit only it: ``clip.videomocap`` and, for actors, its tracking objects (a
tracking object is deleted only when asked). Frames are clip frames; a frame
property left at 0 means the scene's current frame. Every operator is
undoable, says in its poll message why it is greyed out, and on bad input
reports an error naming the problem and changes nothing (the checks of
:mod:`..annotation` run before any edit).
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ...solvers import names
from .. import annotation as ann
from .. import capture_io, contact_proposal
from .. import conversions as conv

TARGETS = [
    ("ACTOR", "Actor", "The active actor (its tracking object and tracks are kept)"),
    ("KEYFRAME", "Keyframe", "The active keyframe of the active actor"),
    ("BONE_DIRECTION", "Bone Direction", "The active hint of the active keyframe"),
    ("CONTACT", "Contact", "The active contact of the active actor"),
]
DIRECTION_ITEMS = [
    ("parent_closer", "Parent Nearer", "The bone's parent end is nearer the camera"),
    ("child_closer", "Child Nearer", "The bone's child end is nearer the camera"),
    ("parallel", "Parallel", "The bone is parallel to the image plane"),
    ("NONE", "Clear", "No hint for this bone"),
]


def _active(items, index):
    return items[index] if 0 <= index < len(items) else None


def target_collection(clip, target):
    """``(owner, collection name, index property name)`` for ``target``, or
    None when the parent item (actor, keyframe) is missing."""
    data = clip.videomocap
    if target == "ACTOR":
        return data, "actors", "active_actor_index"
    actor = _active(data.actors, data.active_actor_index)
    if actor is None:
        return None
    if target == "KEYFRAME":
        return actor, "keyframes", "active_keyframe_index"
    if target == "CONTACT":
        return actor, "contacts", "active_contact_index"
    key = _active(actor.keyframes, actor.active_keyframe_index)
    return None if key is None else (key, "bone_directions", "active_bone_direction_index")


def go_to_clip_frame(scene, clip, frame):
    """Make clip ``frame`` the scene's current frame: assigned (so the editors
    are told and the Clip Editor shows that frame's image), then evaluated."""
    f = conv.clip_to_scene_frame(clip, frame)
    scene.frame_current = f
    scene.frame_set(f)


def frame_or_current(context, clip, frame):
    """``frame``, or the scene's current frame as a clip frame when 0."""
    return int(frame) if frame else ann.current_clip_frame(context.scene, clip)


class _ClipOperator:
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        if capture_io.active_clip(context) is None:
            cls.poll_message_set("Open a movie clip in the Clip Editor first")
            return False
        return True


class _ActorOperator(_ClipOperator):
    @classmethod
    def poll(cls, context):
        if not super().poll(context):
            return False
        if ann.active_actor(capture_io.active_clip(context)) is None:
            cls.poll_message_set("Add an actor first (VideoMocap > Actors)")
            return False
        return True

    def actor_and_object(self, context):
        """``(clip, actor, tracking object)``; raises AnnotationError."""
        clip = capture_io.active_clip(context)
        actor, obj = ann.require_actor(clip)
        return clip, actor, obj


def _refuse(operator, err):
    operator.report({'ERROR'}, str(err))
    return {'CANCELLED'}


# ---------------------------------------------------------------- actors

class VIDEOMOCAP_OT_actor_add(_ClipOperator, bpy.types.Operator):
    """Make the active tracking object an actor, or add a new tracking object
    as one. Requires a movie clip; does not change the frame"""

    bl_idname = "videomocap.actor_add"
    bl_label = "Add Actor"
    bl_description = ("Add an actor: a tracking object of its own (the active one if it is "
                      "nobody's yet) with a mass and a height")

    name: StringProperty(name="Name", description="Name of a new tracking object "
                         "(empty: use the active tracking object, or make \"Actor\")")
    mass_kg: FloatProperty(name="Mass", default=70.0, min=0.0, unit='MASS',
                           description="Body mass in kilograms")
    height_m: FloatProperty(name="Height", default=0.0, min=0.0, unit='LENGTH',
                            description="Standing height; 0 = unknown")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        try:
            actor = ann.add_actor(clip, self.name, self.mass_kg, self.height_m)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        self.report({'INFO'}, f"Actor '{actor.name}' added")
        return {'FINISHED'}


class VIDEOMOCAP_OT_actor_rename(_ActorOperator, bpy.types.Operator):
    """Rename the active actor and its tracking object together. Requires a
    movie clip with an active actor"""

    bl_idname = "videomocap.actor_rename"
    bl_label = "Rename Actor"
    bl_description = "Rename the active actor and its tracking object"

    name: StringProperty(name="Name", description="The actor's new name")

    def invoke(self, context, event):
        self.name = ann.active_actor(capture_io.active_clip(context)).name
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        clip = capture_io.active_clip(context)
        actor = ann.active_actor(clip)
        old = actor.name
        try:
            ann.rename_actor(clip, actor, self.name)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        self.report({'INFO'}, f"Actor '{old}' renamed '{actor.name}'")
        return {'FINISHED'}


class VIDEOMOCAP_OT_actor_footwear(_ActorOperator, bpy.types.Operator):
    """Set the active actor's soles for bare feet (Heel and Ball Height 0: the solve
    estimates them) or for shoes (that estimate plus a trainer's sole, the Shoe
    Lift). Requires a movie clip with an active actor"""

    bl_idname = "videomocap.actor_footwear"
    bl_label = "Footwear"
    bl_description = ("Set the actor's soles for its footwear: the feet in contact place the body "
                      "by them, and the images cannot measure them")

    footwear: EnumProperty(
        name="Footwear",
        items=(("BARE", "Bare Feet", "Heel and Ball Height 0, no Shoe Lift: the solve's bare-foot "
                                     "estimate, scaled with the actor's size"),
               ("SHOES", "Shoes", "That estimate plus 3 cm under heel and ball, about a trainer's or "
                                  "a running shoe's sole (measure the shoe for heels or platforms)")),
        default="SHOES")

    def execute(self, context):
        actor = ann.active_actor(capture_io.active_clip(context))
        (actor.heel_height_m, actor.ball_height_m,
         actor.heel_lift_m, actor.ball_lift_m) = ann.footwear_soles(self.footwear)
        if self.footwear == "BARE":
            self.report({'INFO'}, f"{actor.name}: Heel and Ball Height estimated by the solve (bare feet)")
        else:
            self.report({'INFO'}, f"{actor.name}: Heel and Ball estimated by the solve, "
                                  f"{100 * actor.heel_lift_m:.1f} / {100 * actor.ball_lift_m:.1f} cm "
                                  f"above the bare foot (shoes)")
        return {'FINISHED'}


class VIDEOMOCAP_OT_actor_remove(_ActorOperator, bpy.types.Operator):
    """Remove the active actor; its tracking object and tracks are kept unless
    asked. Requires a movie clip with an active actor"""

    bl_idname = "videomocap.actor_remove"
    bl_label = "Remove Actor"
    bl_description = ("Remove the active actor (its tracking object and tracks are kept "
                      "unless Delete Tracks is on)")

    delete_tracking_object: BoolProperty(
        name="Delete Tracks", default=False,
        description="Also delete the actor's tracking object with all its tracks and markers")

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self)

    def execute(self, context):
        clip = capture_io.active_clip(context)
        name = ann.active_actor(clip).name
        try:
            ann.remove_actor(clip, clip.videomocap.active_actor_index,
                             self.delete_tracking_object)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        self.report({'INFO'}, f"Actor '{name}' removed" +
                    (" with its tracks" if self.delete_tracking_object else ""))
        return {'FINISHED'}


# ---------------------------------------------------------------- generic lists

class VIDEOMOCAP_OT_item_add(_ClipOperator, bpy.types.Operator):
    """Add a keyframe (at the current frame), a bone-direction hint or a
    contact (starting at the current frame). Requires a movie clip and an
    active actor; does not change the frame"""

    bl_idname = "videomocap.item_add"
    bl_label = "Add"
    bl_description = "Add a keyframe, bone-direction hint or contact at the current frame"

    target: EnumProperty(items=TARGETS[1:], name="Item")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        found = target_collection(clip, self.target)
        if found is None:
            self.report({'ERROR'}, "Add an actor (and a keyframe for bone directions) first")
            return {'CANCELLED'}
        owner, name, index_name = found
        items = getattr(owner, name)
        frame = ann.current_clip_frame(context.scene, clip)
        if self.target != "BONE_DIRECTION":
            try:
                ann.check_frame(clip, frame, "frame")
            except ann.AnnotationError as err:
                return _refuse(self, err)
        if self.target == "KEYFRAME":
            _key, created = ann.mark_keyframe(clip, owner, frame)
            if not created:
                self.report({'INFO'}, f"Frame {frame} is already a keyframe")
                return {'CANCELLED'}
            return {'FINISHED'}
        used = {h.bone for h in items} if self.target == "BONE_DIRECTION" else set()
        item = items.add()
        if self.target == "CONTACT":
            item.start = frame
            item.end = frame
        else:
            item.bone = next((b for b in names.BONES if b not in used), item.bone)
        setattr(owner, index_name, len(items) - 1)
        return {'FINISHED'}


class VIDEOMOCAP_OT_item_remove(_ClipOperator, bpy.types.Operator):
    """Remove the active actor, keyframe, bone-direction hint or contact.
    Requires a movie clip; tracks and markers are never deleted"""

    bl_idname = "videomocap.item_remove"
    bl_label = "Remove"
    bl_description = ("Remove the active actor, keyframe, bone-direction hint or contact "
                      "(tracks and markers are kept)")

    target: EnumProperty(items=TARGETS, name="Item")

    def execute(self, context):
        found = target_collection(capture_io.active_clip(context), self.target)
        if found is None:
            self.report({'ERROR'}, f"There is no active {self.target.lower().replace('_', ' ')}"
                        " to remove")
            return {'CANCELLED'}
        owner, name, index_name = found
        items, index = getattr(owner, name), getattr(owner, index_name)
        if not 0 <= index < len(items):
            self.report({'ERROR'}, f"There is no active {self.target.lower().replace('_', ' ')}"
                        " to remove")
            return {'CANCELLED'}
        items.remove(index)
        setattr(owner, index_name, max(0, min(index, len(items) - 1)))
        return {'FINISHED'}


# ---------------------------------------------------------------- keyframes

class VIDEOMOCAP_OT_keyframe_toggle(_ActorOperator, bpy.types.Operator):
    """Mark or unmark a frame (0: the current frame) as a keyframe of the active
    actor. Unmarking removes the keyframe's bone hints and keeps its markers.
    Requires a movie clip with an active actor; the frame must be in the clip"""

    bl_idname = "videomocap.keyframe_toggle"
    bl_label = "Mark Keyframe"
    bl_description = ("Mark the current frame as a keyframe of the active actor, or unmark "
                      "it if it is one (its markers are kept)")

    action: EnumProperty(name="Action", default='TOGGLE', items=[
        ('TOGGLE', "Toggle", "Mark the frame, or unmark it if it is a keyframe"),
        ('MARK', "Mark", "Make the frame a keyframe"),
        ('UNMARK', "Unmark", "Make the frame an ordinary frame again"),
    ])
    frame: IntProperty(name="Frame", default=0, min=0,
                       description="Clip frame (0: the current frame)")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        actor = ann.active_actor(clip)
        frame = frame_or_current(context, clip, self.frame)
        try:
            ann.check_frame(clip, frame)
            is_key = ann.find_keyframe(actor, frame) >= 0
            if self.action == 'UNMARK' or (self.action == 'TOGGLE' and is_key):
                left = ann.unmark_keyframe(clip, actor, frame)
                self.report({'INFO'}, f"Frame {frame} is no longer a keyframe"
                            + (f"; its {left} marker(s) stay (exported as corrections)"
                               if left else ""))
                return {'FINISHED'}
            _key, created = ann.mark_keyframe(clip, actor, frame)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        if not created:
            self.report({'INFO'}, f"Frame {frame} is already a keyframe")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Frame {frame} marked as a keyframe of '{actor.name}'")
        return {'FINISHED'}


class VIDEOMOCAP_OT_keyframe_jump(_ActorOperator, bpy.types.Operator):
    """Go to a keyframe of the active actor: a given one, or the next or
    previous from the current frame. Changes the scene frame and the active
    keyframe (undoable, so Undo also restores the frame)"""

    bl_idname = "videomocap.keyframe_jump"
    bl_label = "Jump to Keyframe"
    bl_description = "Go to a keyframe of the active actor (the chosen, next or previous one)"

    target: EnumProperty(name="Keyframe", default='INDEX', items=[
        ('INDEX', "Chosen", "The keyframe number Index in the list"),
        ('NEXT', "Next", "The first keyframe after the current frame"),
        ('PREVIOUS', "Previous", "The last keyframe before the current frame"),
    ])
    index: IntProperty(name="Index", default=-1, min=-1,
                       description="Keyframe number in the list (-1: the active keyframe)")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        actor = ann.active_actor(clip)
        frames = [k.frame for k in actor.keyframes]
        if not frames:
            self.report({'ERROR'}, f"Actor '{actor.name}' has no keyframes: mark one first")
            return {'CANCELLED'}
        current = ann.current_clip_frame(context.scene, clip)
        if self.target == 'INDEX':
            i = actor.active_keyframe_index if self.index < 0 else self.index
            if not 0 <= i < len(frames):
                self.report({'ERROR'}, f"Actor '{actor.name}' has {len(frames)} keyframes; "
                            f"there is no keyframe number {i + 1}")
                return {'CANCELLED'}
        elif self.target == 'NEXT':
            i = next((j for j, f in enumerate(frames) if f > current), None)
        else:
            i = next((j for j in reversed(range(len(frames))) if frames[j] < current), None)
        if i is None:
            self.report({'INFO'}, f"No {self.target.lower()} keyframe")
            return {'CANCELLED'}
        actor.active_keyframe_index = i
        go_to_clip_frame(context.scene, clip, frames[i])
        return {'FINISHED'}


# ---------------------------------------------------------------- bone directions

class VIDEOMOCAP_OT_bone_direction_set(_ActorOperator, bpy.types.Operator):
    """Set or clear a bone-direction hint at a keyframe: the named bone, or
    the bone the selected tracks designate (both its ends, or its child point
    as the active track). Requires a movie clip with an active actor; the frame
    (0: current) must be one of its keyframes"""

    bl_idname = "videomocap.bone_direction_set"
    bl_label = "Set Bone Direction"
    bl_description = ("Say which end of a bone is nearer the camera at this keyframe "
                      "(the selected bone, or the one named)")

    direction: EnumProperty(name="Direction", items=DIRECTION_ITEMS, default='parent_closer')
    bone: StringProperty(name="Bone", default="",
                         description="Bone name (empty: the bone of the selected tracks)",
                         search=lambda self, context, text: [b for b in names.BONES
                                                             if text.lower() in b.lower()])
    frame: IntProperty(name="Frame", default=0, min=0,
                       description="Keyframe (0: the current frame)")

    def execute(self, context):
        try:
            clip, actor, obj = self.actor_and_object(context)
            frame = frame_or_current(context, clip, self.frame)
            ann.require_keyframe(clip, actor, frame)
            bone = self.bone or ann.bone_of_selection(obj)
            direction = None if self.direction == 'NONE' else self.direction
            _previous, also = ann.set_bone_direction(clip, actor, frame, bone, direction)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        label = dict((i[0], i[1]) for i in DIRECTION_ITEMS)
        text = f"{bone} at frame {frame}: {label[self.direction].lower()}"
        if also:
            text += f" (and {also[0]}: {label[also[1]].lower()}, as the pelvis requires)"
        self.report({'INFO'}, text)
        return {'FINISHED'}


# ---------------------------------------------------------------- contacts

def _search_points(_self, _context, text):
    return [p for p in names.POINTS if text.lower() in p.lower()]


class VIDEOMOCAP_OT_contact_add(_ActorOperator, bpy.types.Operator):
    """Add a contact to the active actor after checking it as the capture
    format does (known points, a foot for a ground contact, frames in the clip,
    start <= end). Requires a movie clip with an active actor"""

    bl_idname = "videomocap.contact_add"
    bl_label = "Add Contact"
    bl_description = ("Add a ground, fixed or distance contact over a range of frames to the "
                      "active actor")

    kind: EnumProperty(name="Kind", items=[
        ("ground", "Ground", "The foot sole under the point rests on the ground"),
        ("fixed", "Fixed", "The point is stationary at an unknown place (bar, chair, wall)"),
        ("distance", "Distance", "Two points keep a constant distance (hands on a barbell)"),
    ])
    point: StringProperty(name="Point", default="toe.L", search=_search_points,
                          description="The point in contact (a foot point for Ground)")
    point_b: StringProperty(name="Second Point", default="wrist.R", search=_search_points,
                            description="The other point of a Distance contact")
    start: IntProperty(name="Start", default=0, min=0,
                       description="First frame (0: the current frame)")
    end: IntProperty(name="End", default=0, min=0,
                     description="Last frame, inclusive (0: the current frame)")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        actor = ann.active_actor(clip)
        start = frame_or_current(context, clip, self.start)
        end = frame_or_current(context, clip, self.end)
        try:
            c = ann.add_contact(clip, actor, self.kind, self.point,
                                self.point_b if self.kind == "distance" else None, start, end)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        what = f"{c.point}-{c.point_b}" if c.kind == "distance" else c.point
        self.report({'INFO'}, f"Contact {c.kind} {what}, frames {c.start}..{c.end} added")
        return {'FINISHED'}


def _keyframe_observations(clip, obj, frames):
    """uv (K, 18, 2) capture pixels and observed (K, 18) of the enabled
    markers at ``frames``, and ``{foot point: (frames, uv)}`` of its enabled
    markers at the other frames in between (distortion ignored: a proposal
    needs no precision)."""
    import numpy as np

    w, h = clip.size
    uv = np.zeros((len(frames), len(names.POINTS), 2))
    observed = np.zeros((len(frames), len(names.POINTS)), bool)
    for k, f in enumerate(frames):
        for p, (x, y) in ann.point_positions(obj, f).items():
            uv[k, names.POINT_INDEX[p]] = (x * w, (1.0 - y) * h)
            observed[k, names.POINT_INDEX[p]] = True
    keys, between = set(frames), {}
    for p in names.FOOT_CONTACT_POINTS:
        track = obj.tracks.get(p)
        rows = [(m.frame, m.co[0] + track.offset[0], m.co[1] + track.offset[1])
                for m in (track.markers if track is not None else ())
                if not m.mute and m.frame not in keys and frames[0] < m.frame < frames[-1]]
        if rows:
            f, x, y = np.array(rows, dtype=float).T
            between[p] = (f.astype(int), np.column_stack([x * w, (1.0 - y) * h]))
    return uv, observed, between


def _result_points(context, clip, actor, frames):
    """World points (K, 18, 3) of the actor's imported result armature at
    ``frames`` (NaN where unknown), or None when there is none. Evaluates the
    scene at those frames and restores the current one."""
    import numpy as np

    from ..armature_io import ROLE_ARMATURE, TAG_ROLE, actor_of  # the result side's tags

    arm = next((o for o in bpy.data.objects
                if o.type == 'ARMATURE' and actor_of(o) == actor.name
                and o.get(TAG_ROLE) == ROLE_ARMATURE), None)
    if arm is None:
        return None
    scene = context.scene
    keep = scene.frame_current
    X = np.full((len(frames), len(names.POINTS), 3), np.nan)
    try:
        for k, f in enumerate(frames):
            scene.frame_set(conv.clip_to_scene_frame(clip, f))
            pose = arm.evaluated_get(context.evaluated_depsgraph_get()).pose
            mw = arm.matrix_world
            for bone, (a, b) in names.BONE_ENDS.items():
                pb = pose.bones.get(bone)
                if pb is not None:
                    X[k, names.POINT_INDEX[a]] = tuple(mw @ pb.head)
                    X[k, names.POINT_INDEX[b]] = tuple(mw @ pb.tail)
    finally:
        scene.frame_set(keep)
    return X


class VIDEOMOCAP_OT_contacts_propose(_ActorOperator, bpy.types.Operator):
    """Propose ground contacts of the active actor where a foot is low and
    still across consecutive keyframes: from the 3D key poses of its imported
    result when there is one, else from the 2D annotation (static camera only).
    Adds them as proposed contacts (left out of the capture until accepted);
    never changes the user's contacts. Requires a movie clip with an active
    actor and at least two annotated keyframes"""

    bl_idname = "videomocap.contacts_propose"
    bl_label = "Propose Ground Contacts"
    bl_description = ("Propose ground contacts where a foot is low and still between "
                      "keyframes; accept or reject them afterwards")

    source: EnumProperty(name="From", default='AUTO', items=[
        ('AUTO', "Automatic", "The actor's solved key poses if imported, else the 2D annotation"),
        ('IMAGE', "2D Annotation", "The annotated points at the keyframes (static camera)"),
        ('RESULT', "Key Poses", "The actor's imported result (the keyframe solver's 3D poses)"),
    ])

    def execute(self, context):
        try:
            clip, actor, obj = self.actor_and_object(context)
        except ann.AnnotationError as err:
            return _refuse(self, err)
        frames = [k.frame for k in actor.keyframes]
        if len(frames) < 2:
            self.report({'ERROR'}, f"Actor '{actor.name}' needs two keyframes or more to "
                        "judge whether a foot is still")
            return {'CANCELLED'}
        X = None
        if self.source in ('AUTO', 'RESULT'):
            X = _result_points(context, clip, actor, frames)
            if X is None and self.source == 'RESULT':
                self.report({'ERROR'}, f"No imported result of actor '{actor.name}': import "
                            "one (Import Result) or propose from the 2D annotation")
                return {'CANCELLED'}
        if X is not None:
            found = contact_proposal.propose_from_world(frames, X, actor.height_m or None,
                                                        soles=ann.actor_soles(actor))
            origin = "the solved key poses"
        else:
            if context.scene.videomocap.camera_mode == "MOVING":
                self.report({'ERROR'}, "The camera moves, so a planted foot moves in the "
                            "image: solve the keyframes and import the result, then propose "
                            "from the key poses")
                return {'CANCELLED'}
            uv, observed, between = _keyframe_observations(clip, obj, frames)
            if (observed.sum(axis=1) >= contact_proposal.MIN_POINTS).sum() < 2:
                self.report({'ERROR'}, f"Fewer than two keyframes of '{actor.name}' have "
                            f"{contact_proposal.MIN_POINTS} annotated points: place the "
                            "joints first")
                return {'CANCELLED'}
            found = contact_proposal.propose_from_image(frames, uv, observed, between)
            origin = "the 2D annotation"
        existing = [(c.point, c.start, c.end) for c in actor.contacts if c.kind == "ground"]
        new = [c for c in found if not contact_proposal.overlaps(c, existing)]
        for point, start, end in new:
            ann.add_contact(clip, actor, "ground", point, None, start, end, proposed=True)
        if not new:
            self.report({'INFO'}, f"No new ground contact found from {origin}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"{len(new)} ground contact(s) proposed from {origin}: check "
                    "them, then Accept")
        return {'FINISHED'}


class VIDEOMOCAP_OT_contacts_accept(_ActorOperator, bpy.types.Operator):
    """Accept proposed contacts of the active actor (the active one, or all):
    they become ordinary contacts, exported with the capture"""

    bl_idname = "videomocap.contacts_accept"
    bl_label = "Accept Proposed Contacts"
    bl_description = "Accept the proposed contacts (all, or only the active one)"

    only_active: BoolProperty(name="Only Active", default=False,
                              description="Accept only the active contact")

    def execute(self, context):
        actor = ann.active_actor(capture_io.active_clip(context))
        items = [actor.contacts[actor.active_contact_index]] if self.only_active and \
            0 <= actor.active_contact_index < len(actor.contacts) else list(actor.contacts)
        chosen = [c for c in items if c.is_proposed]
        if not chosen:
            self.report({'ERROR'}, "No proposed contact to accept" +
                        (": the active contact is not a proposal" if self.only_active else ""))
            return {'CANCELLED'}
        for c in chosen:
            c.is_proposed = False
        self.report({'INFO'}, f"{len(chosen)} contact(s) accepted")
        return {'FINISHED'}


class VIDEOMOCAP_OT_contacts_reject(_ActorOperator, bpy.types.Operator):
    """Remove the proposed (not accepted) contacts of the active actor; the
    user's own contacts stay"""

    bl_idname = "videomocap.contacts_reject"
    bl_label = "Reject Proposed Contacts"
    bl_description = "Remove every proposed contact that was not accepted"

    def execute(self, context):
        actor = ann.active_actor(capture_io.active_clip(context))
        doomed = [i for i, c in enumerate(actor.contacts) if c.is_proposed]
        if not doomed:
            self.report({'ERROR'}, "No proposed contact to reject")
            return {'CANCELLED'}
        for i in reversed(doomed):
            actor.contacts.remove(i)
        actor.active_contact_index = max(0, min(actor.active_contact_index,
                                                len(actor.contacts) - 1))
        self.report({'INFO'}, f"{len(doomed)} proposed contact(s) removed")
        return {'FINISHED'}


classes = (
    VIDEOMOCAP_OT_actor_add,
    VIDEOMOCAP_OT_actor_rename,
    VIDEOMOCAP_OT_actor_footwear,
    VIDEOMOCAP_OT_actor_remove,
    VIDEOMOCAP_OT_item_add,
    VIDEOMOCAP_OT_item_remove,
    VIDEOMOCAP_OT_keyframe_toggle,
    VIDEOMOCAP_OT_keyframe_jump,
    VIDEOMOCAP_OT_bone_direction_set,
    VIDEOMOCAP_OT_contact_add,
    VIDEOMOCAP_OT_contacts_propose,
    VIDEOMOCAP_OT_contacts_accept,
    VIDEOMOCAP_OT_contacts_reject,
)

register, unregister = bpy.utils.register_classes_factory(classes)
