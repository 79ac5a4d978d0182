"""The "VideoMocap" tab of the Clip Editor's sidebar (CLIP_EDITOR / UI).

Panels, in the order of the work: Actors (with Track Points), Keyframes (with
Points and Bone Directions), Contacts, Camera, Overlay, Solver, Capture File.
They only draw; every edit goes through properties or operators.
"""

import bpy

from ..solvers import names
from . import annotation as ann
from . import camera_io, scene_lines
from .capture_io import tracking_object
from .overlay import HINT_LABELS

_LEVEL_ICONS = {"ERROR": 'ERROR', "WARNING": 'ERROR', "INFO": 'INFO'}
_STATE_ICONS = {"placed": 'KEYFRAME_HLT', "tracked": 'TRACKER', "occluded": 'HIDE_ON',
                "missing": 'DOT'}
_DIRECTION_ICONS = {"parent_closer": 'TRIA_UP', "child_closer": 'TRIA_DOWN',
                    "parallel": 'REMOVE', "NONE": 'X'}


def _wrapped(layout, text, icon='NONE', width=32):
    """A label broken into lines of about ``width`` characters."""
    col = layout.column(align=True)
    words, line = text.split(), ""
    first = True
    for word in words:
        if line and len(line) + 1 + len(word) > width:
            col.label(text=line, icon=icon if first else 'BLANK1')
            first, line = False, word
        else:
            line = f"{line} {word}" if line else word
    if line:
        col.label(text=line, icon=icon if first else 'BLANK1')


class VIDEOMOCAP_UL_actors(bpy.types.UIList):
    """Actors of the clip; a red icon marks a missing tracking object."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_prop):
        ok = tracking_object(data.id_data, item.name) is not None
        layout.label(text=item.name, icon='ARMATURE_DATA' if ok else 'ERROR')
        layout.label(text=f"{item.mass_kg:.0f} kg")


class VIDEOMOCAP_UL_keyframes(bpy.types.UIList):
    """Keyframes of the active actor, with a jump button each."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_prop,
                  index=0):
        clip = data.id_data
        obj = tracking_object(clip, data.name)
        n = sum(1 for p in names.POINTS if obj is not None and
                ann.point_state(obj, p, item.frame) in ("placed", "tracked"))
        row = layout.row(align=True)
        current = ann.current_clip_frame(context.scene, clip) == item.frame
        row.label(text=str(item.frame), icon='KEYTYPE_KEYFRAME_VEC' if current
                  else 'KEYFRAME')
        row.label(text=f"{n}/{len(names.POINTS)}")
        row.label(text=f"{len(item.bone_directions)} hints")
        op = row.operator("videomocap.keyframe_jump", text="", icon='TIME', emboss=False)
        op.target, op.index = 'INDEX', index


class VIDEOMOCAP_UL_contacts(bpy.types.UIList):
    """Contacts of the active actor: icon = kind (ground, fixed, distance), a
    question mark for a proposal not accepted yet, a warning for an invalid one."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_prop):
        points = f"{item.point} - {item.point_b}" if item.kind == "distance" else item.point
        bad = ann.contact_problem(data.id_data, item)
        icon = 'ERROR' if bad else ('QUESTION' if item.is_proposed else
                                    {"ground": 'SNAP_FACE', "fixed": 'PINNED',
                                     "distance": 'DRIVER_DISTANCE'}[item.kind])
        layout.label(text=points, icon=icon)
        layout.label(text=f"{item.start}-{item.end}" + (" ?" if item.is_proposed else ""))


def _active_actor(context):
    clip = context.edit_movieclip
    return ann.active_actor(clip) if clip is not None else None


class _Panel:
    bl_space_type = 'CLIP_EDITOR'
    bl_region_type = 'UI'
    bl_category = "VideoMocap"

    @classmethod
    def poll(cls, context):
        return context.edit_movieclip is not None


class _ActorPanel(_Panel):
    @classmethod
    def poll(cls, context):
        return super().poll(context) and _active_actor(context) is not None


class VIDEOMOCAP_PT_actors(_Panel, bpy.types.Panel):
    """Actors: one tracking object each, with mass and height."""

    bl_label = "Actors"

    def draw(self, context):
        layout = self.layout
        clip = context.edit_movieclip
        data = clip.videomocap
        row = layout.row()
        row.template_list("VIDEOMOCAP_UL_actors", "", data, "actors", data,
                          "active_actor_index", rows=2)
        col = row.column(align=True)
        col.operator("videomocap.actor_add", icon='ADD', text="")
        col.operator("videomocap.actor_remove", icon='REMOVE', text="")
        col.separator()
        col.operator("videomocap.actor_rename", icon='GREASEPENCIL', text="")
        actor = _active_actor(context)
        if actor is None:
            _wrapped(layout, "Add an actor: a tracking object of its own for each person",
                     'INFO')
            return
        if tracking_object(clip, actor.name) is None:
            _wrapped(layout, f"No tracking object '{actor.name}': rename the actor",
                     'ERROR')
        col = layout.column()
        col.use_property_split = True
        col.prop(actor, "mass_kg")
        col.prop(actor, "height_m")
        col.prop(actor, "annotation_sigma_px")
        col.prop(actor, "pose_prior")
        # 0 means "estimate it": say so rather than show a sole 0 m high
        col.prop(actor, "heel_height_m", text="Heel Height" if actor.heel_height_m > 0 else "Heel (auto)")
        col.prop(actor, "ball_height_m", text="Ball Height" if actor.ball_height_m > 0 else "Ball (auto)")
        if actor.heel_lift_m > 0 or actor.ball_lift_m > 0:
            col.prop(actor, "heel_lift_m", text="Shoe Lift Heel")
            col.prop(actor, "ball_lift_m", text="Shoe Lift Ball")
        row = col.row(align=True)
        row.operator("videomocap.actor_footwear", text="Bare Feet").footwear = 'BARE'
        row.operator("videomocap.actor_footwear", text="Shoes").footwear = 'SHOES'
        col.prop(actor, "color")


class VIDEOMOCAP_PT_track_points(_ActorPanel, bpy.types.Panel):
    """Points the 2D tracker follows between keyframes."""

    bl_label = "Track Points"
    bl_parent_id = "VIDEOMOCAP_PT_actors"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        self.layout.grid_flow(columns=3, even_columns=True).prop(
            _active_actor(context), "track_points", expand=True)


class VIDEOMOCAP_PT_keyframes(_ActorPanel, bpy.types.Panel):
    """Keyframes (annotated poses) of the active actor."""

    bl_label = "Keyframes"

    def draw(self, context):
        layout = self.layout
        clip = context.edit_movieclip
        actor = _active_actor(context)
        frame = ann.current_clip_frame(context.scene, clip)
        is_key = ann.find_keyframe(actor, frame) >= 0
        row = layout.row(align=True)
        row.operator("videomocap.keyframe_jump", text="", icon='PREV_KEYFRAME').target = \
            'PREVIOUS'
        row.operator("videomocap.keyframe_toggle",
                     text=f"Unmark Frame {frame}" if is_key else f"Mark Frame {frame}",
                     icon='KEYFRAME_HLT' if is_key else 'KEYFRAME', depress=is_key)
        row.operator("videomocap.keyframe_jump", text="", icon='NEXT_KEYFRAME').target = 'NEXT'
        layout.template_list("VIDEOMOCAP_UL_keyframes", "", actor, "keyframes", actor,
                             "active_keyframe_index", rows=3)
        row = layout.row()
        row.scale_y = 1.4
        row.operator("videomocap.place_joints", icon='RESTRICT_SELECT_OFF')
        layout.operator("videomocap.import_keypoints", icon='IMPORT')
        if len(actor.keyframes) < 2:
            _wrapped(layout, "The solver needs two keyframes at least: the first and last "
                     "frames to reconstruct", 'INFO')


class VIDEOMOCAP_PT_points(_ActorPanel, bpy.types.Panel):
    """The 18 points at the current frame: placed, tracked, occluded or missing."""

    bl_label = "Points"
    bl_parent_id = "VIDEOMOCAP_PT_keyframes"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        clip = context.edit_movieclip
        actor = _active_actor(context)
        obj = tracking_object(clip, actor.name)
        frame = ann.current_clip_frame(context.scene, clip)
        grid = self.layout.grid_flow(columns=2, even_columns=True, align=True)
        for p in names.POINTS:
            state = ann.point_state(obj, p, frame) if obj is not None else "missing"
            row = grid.row(align=True)
            row.label(text=p, icon=_STATE_ICONS[state])
            op = row.operator("videomocap.place_joints", text="", icon='RESTRICT_SELECT_OFF',
                              emboss=False)
            op.start = p
        self.layout.label(text="Placed, tracked, occluded, missing", icon='INFO')


class VIDEOMOCAP_PT_bone_directions(_ActorPanel, bpy.types.Panel):
    """Which end of each bone is nearer the camera, at the active keyframe."""

    bl_label = "Bone Directions"
    bl_parent_id = "VIDEOMOCAP_PT_keyframes"

    @classmethod
    def poll(cls, context):
        actor = _active_actor(context) if _Panel.poll(context) else None
        return actor is not None and 0 <= actor.active_keyframe_index < len(actor.keyframes)

    def draw(self, context):
        layout = self.layout
        actor = _active_actor(context)
        key = actor.keyframes[actor.active_keyframe_index]
        layout.label(text=f"Keyframe {key.frame}; Alt 1/2/3/0: selected bone")
        col = layout.column(align=True)
        for bone in names.BONES:
            current = ann.bone_direction(key, bone) or "NONE"
            row = col.row(align=True)
            split = row.split(factor=0.42, align=True)
            split.label(text=bone)
            buttons = split.row(align=True)
            for d in ("parent_closer", "child_closer", "parallel", "NONE"):
                op = buttons.operator("videomocap.bone_direction_set", text="",
                                      icon=_DIRECTION_ICONS[d], depress=current == d)
                op.bone, op.direction, op.frame = bone, d, key.frame
        legend = layout.column(align=True)
        for d, icon in _DIRECTION_ICONS.items():
            label = HINT_LABELS[None if d == "NONE" else d]
            legend.label(text=f"{label}" + {"parent_closer": " (orange)",
                                            "child_closer": " (blue)",
                                            "parallel": " (green)",
                                            "NONE": " (grey)"}[d], icon=icon)


class VIDEOMOCAP_PT_contacts(_ActorPanel, bpy.types.Panel):
    """Ground, fixed and distance contacts of the active actor."""

    bl_label = "Contacts"

    def draw(self, context):
        layout = self.layout
        clip = context.edit_movieclip
        actor = _active_actor(context)
        row = layout.row()
        row.template_list("VIDEOMOCAP_UL_contacts", "", actor, "contacts", actor,
                          "active_contact_index", rows=3)
        col = row.column(align=True)
        col.operator("videomocap.contact_add", icon='ADD', text="")
        col.operator("videomocap.item_remove", icon='REMOVE', text="").target = "CONTACT"
        row = layout.row(align=True)
        row.operator("videomocap.contacts_propose", icon='SNAP_FACE', text="Propose")
        proposed = any(c.is_proposed for c in actor.contacts)
        sub = row.row(align=True)
        sub.enabled = proposed
        sub.operator("videomocap.contacts_accept", icon='CHECKMARK', text="Accept")
        sub.operator("videomocap.contacts_reject", icon='X', text="Reject")
        i = actor.active_contact_index
        if 0 <= i < len(actor.contacts):
            contact = actor.contacts[i]
            col = layout.column()
            col.use_property_split = True
            col.prop(contact, "kind")
            col.prop(contact, "point")
            if contact.kind == "distance":
                col.prop(contact, "point_b")
            sub = col.column(align=True)
            sub.prop(contact, "start")
            sub.prop(contact, "end")
            if contact.is_proposed:
                col.operator("videomocap.contacts_accept", text="Accept This One",
                             icon='CHECKMARK').only_active = True
            bad = ann.contact_problem(clip, contact)
            if bad:
                _wrapped(layout, bad, 'ERROR')


class VIDEOMOCAP_PT_camera(_Panel, bpy.types.Panel):
    """What is known of the camera: static or moving, focal length, pose."""

    bl_label = "Camera"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.videomocap
        clip = context.edit_movieclip
        col = layout.column()
        col.use_property_split = True
        col.prop(settings, "camera_mode")
        mode = settings.camera_mode
        tcam = clip.tracking.camera
        if mode == "STATIC_UNKNOWN_FOCAL":
            # the keyframes' points do not tell the focal length, so the solver holds its
            # first guess, solvers.keyframes.solve.focal_guess: the lens the video file
            # states, else 1.1 x the longer image side, 38 mm full-frame for 4:3, 41 mm for
            # 16:9 (docs/design/keyframes.md, "Session 11" and "Session 26")
            lens = camera_io.stated_lens(clip)
            if lens.equivalent_mm is not None:
                col.label(text=f"Video states a {lens.equivalent_mm:g} mm lens", icon='CHECKMARK')
                if lens.lens_model:
                    col.label(text=lens.lens_model)
                col.label(text="The solve starts from it")
            else:
                col.label(text="Assumed lens: about 40 mm", icon='INFO')
                col.label(text="Set Known Focal if the lens is known,")
                col.label(text="or measure it from Scene Lines below")
            layout.operator("videomocap.focal_from_equivalent", icon='CAMERA_DATA')
        elif mode == "STATIC_KNOWN":
            col.label(text=f"Focal: {tcam.focal_length:.1f} mm = "
                      f"{tcam.focal_length_pixels:.0f} px")
            col.prop(tcam, "focal_length")
            col.prop(tcam, "sensor_width")
            layout.operator("videomocap.focal_from_equivalent", icon='CAMERA_DATA')
        if mode in ("STATIC_UNKNOWN_FOCAL", "STATIC_KNOWN"):
            _draw_scene_lines(layout, context, clip)
        if mode in ("STATIC_POSED", "MOVING"):
            col.prop(settings, "camera_object")
        if mode == "MOVING":
            rec = clip.tracking.reconstruction
            if rec.is_valid:
                col.label(text=f"Solved: {len(rec.cameras)} cameras, "
                          f"{rec.average_error:.2f} px", icon='CHECKMARK')
            box = layout.column(align=True)
            box.operator("clip.solve_camera", icon='CAMERA_DATA')
            box.operator("clip.setup_tracking_scene", icon='SCENE_DATA')
            box.operator("clip.set_plane", text="Set Floor", icon='AXIS_TOP').plane = 'FLOOR'
        for level, message in camera_io.camera_warnings(context.scene, clip, settings):
            _wrapped(layout, message, _LEVEL_ICONS[level])


def _draw_scene_lines(layout, context, clip):
    """The scene lines a static camera's focal length can be measured from."""
    box = layout.box()
    na, nb = scene_lines.line_counts(clip, ann.current_clip_frame(context.scene, clip))
    box.label(text=f"Scene Lines: A {na}, B {nb}", icon='IPO_LINEAR')
    row = box.row(align=True)
    row.operator("videomocap.add_line", text="Add Line A").direction = 'A'
    row.operator("videomocap.add_line", text="Add Line B").direction = 'B'
    box.prop(clip.videomocap, "lines_horizontal")
    box.operator("videomocap.focal_from_lines", icon='CAMERA_DATA')
    if clip.videomocap.lines_focal:
        poor = clip.videomocap.lines_focal_poor
        box.label(text=f"Measured: {clip.videomocap.lines_focal}", icon='ERROR' if poor else 'CHECKMARK')
        if poor:
            box.label(text="Poorly determined: mark longer lines")
        if clip.videomocap.has_world_up:
            tilt, roll = camera_io.world_up_tilt_roll_deg(clip)
            box.label(text=f"Tilt {tilt:.1f}°, roll {roll:.1f}° "
                      f"(±{clip.videomocap.world_up_sigma_deg:.1f}°)")


class VIDEOMOCAP_PT_overlay(_Panel, bpy.types.Panel):
    """How the annotated skeleton is drawn over the frame."""

    bl_label = "Overlay"
    bl_options = {'DEFAULT_CLOSED'}

    def draw_header(self, context):
        self.layout.prop(context.scene.videomocap, "show_overlay", text="")

    def draw(self, context):
        settings = context.scene.videomocap
        col = self.layout.column()
        col.use_property_split = True
        col.active = settings.show_overlay
        col.prop(settings, "overlay_labels")
        col.prop(settings, "overlay_all_actors")
        col.prop(settings, "overlay_legend")


class VIDEOMOCAP_PT_solver(_Panel, bpy.types.Panel):
    """Settings of the reconstruction."""

    bl_label = "Solver"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        col = self.layout.column()
        col.use_property_split = True
        col.prop(context.scene.videomocap, "friction_mu")
        col.prop(context.scene.videomocap, "use_physics")
        sub = col.column()
        sub.active = context.scene.videomocap.use_physics
        sub.prop(context.scene.videomocap, "physics_mode")
        sub.prop(context.scene.videomocap, "soft_contact_ends")
        sub.prop(context.scene.videomocap, "adaptive_smoothing")


class VIDEOMOCAP_PT_capture_file(_Panel, bpy.types.Panel):
    """Export the annotation as a capture file, or import one."""

    bl_label = "Capture File"

    def draw(self, context):
        row = self.layout.row(align=True)
        row.operator("videomocap.export_capture", icon='EXPORT')
        row.operator("videomocap.import_capture", icon='IMPORT')


classes = (
    VIDEOMOCAP_UL_actors,
    VIDEOMOCAP_UL_keyframes,
    VIDEOMOCAP_UL_contacts,
    VIDEOMOCAP_PT_actors,
    VIDEOMOCAP_PT_track_points,
    VIDEOMOCAP_PT_keyframes,
    VIDEOMOCAP_PT_points,
    VIDEOMOCAP_PT_bone_directions,
    VIDEOMOCAP_PT_contacts,
    VIDEOMOCAP_PT_camera,
    VIDEOMOCAP_PT_overlay,
    VIDEOMOCAP_PT_solver,
    VIDEOMOCAP_PT_capture_file,
)

register, unregister = bpy.utils.register_classes_factory(classes)
