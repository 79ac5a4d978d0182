"""Result operators: import a result, retarget it, export forces, torques and BVH.

Operators and what they need:

* ``videomocap.import_result`` (file browser, undoable): reads a
  ``videomocap.result/1`` file and builds, for every actor, an armature keyed at
  every frame, its torques and its force empties, replacing that actor's
  previous result; an invalid file or a failed build changes nothing.
* ``videomocap.retarget`` (undoable): the active object is the target
  armature; the source is the selected VideoMocap armature, else the only one.
* ``videomocap.export_forces_csv``, ``videomocap.export_opensim``,
  ``videomocap.export_bvh`` (file browsers, change no data): the actor is the
  active object's (armature or force empty), else the only one in the file, or
  the ``actor`` property when set.

``menu_import`` / ``menu_export`` draw entries for File > Import / Export.
"""

import os

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from .. import conversions, exports, forces_io, keyframes, result_import, result_pose, retarget
from ..armature_io import actor_of
from ...solvers.formats import DocumentError, read_json


def _replay(operator, log):
    for level, message in log:
        operator.report({level}, message)


def _active_clip(context):
    # the clip whose frame numbers the result uses (as capture_io.active_clip)
    return getattr(context, "edit_movieclip", None) or context.scene.active_clip


def _frame_offset(context):
    clip = _active_clip(context)
    return 0 if clip is None else conversions.clip_to_scene_frame(clip, 1) - 1


def _fps(context):
    clip = _active_clip(context)
    if clip is not None and clip.fps > 0:
        return float(clip.fps)
    return context.scene.render.fps / context.scene.render.fps_base


def result_armature(context, actor=""):
    """``(armature, why_not)``: the VideoMocap armature an export works on."""
    armatures = result_import.actor_armatures()
    if not armatures:
        return None, "Import a VideoMocap result first (File > Import > VideoMocap Result)"
    if actor:
        if actor not in armatures:
            return None, f"No imported result of actor '{actor}'; actors: {', '.join(sorted(armatures))}"
        return armatures[actor], None
    obj = context.active_object
    if obj is not None and actor_of(obj) in armatures:
        return armatures[actor_of(obj)], None
    if len(armatures) == 1:
        return next(iter(armatures.values())), None
    return None, "Several actors are imported: select one's armature or force arrow"


def _poll_result(cls, context):
    arm, why = result_armature(context)
    if arm is None:
        cls.poll_message_set(why)
        return False
    return True


class VIDEOMOCAP_OT_import_result(bpy.types.Operator, ImportHelper):
    """Import a VideoMocap result: an armature per actor keyed at every frame, its joint
    torques and its contact-force arrows.

    Replaces only the previous result of the same actors (a character bound to the old
    armature follows the new one); an invalid file changes nothing. Undoable."""

    bl_idname = "videomocap.import_result"
    bl_label = "Import VideoMocap Result"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        if context.scene is None or context.view_layer is None:
            cls.poll_message_set("Needs a scene and a view layer")
            return False
        return True

    def execute(self, context):
        name = bpy.path.basename(self.filepath)
        try:
            doc = read_json(self.filepath)
            result, motions = result_pose.read_result(doc)
        except OSError as err:
            self.report({'ERROR'}, f"cannot read '{self.filepath}': {err.strerror or err}")
            return {'CANCELLED'}
        except DocumentError as err:
            self.report({'ERROR'}, f"{name}: {err}")
            return {'CANCELLED'}
        if context.mode != 'OBJECT':
            bpy.ops.object.mode_set(mode='OBJECT')
        try:
            armatures = result_import.import_motions(context, motions, _frame_offset(context))
        except Exception as err:  # a failed build leaves the previous result in place
            self.report({'ERROR'}, f"{name}: import failed, the previous result is kept: {err}")
            return {'CANCELLED'}
        _attach_review(context, doc, result, armatures)
        for motion, actor in zip(motions, result.actors):
            for w in motion.warnings:
                self.report({'WARNING'}, w)
            if actor.status is not None and not actor.converged:
                self.report({'WARNING'}, f"{actor.name}: the solver reported '{actor.status}'"
                            + (f": {actor.diagnostics.get('message')}"
                               if actor.diagnostics.get("message") else ""))
        self.report({'INFO'}, f"Imported {len(armatures)} actor(s) from {name}: "
                    + ", ".join(f"{m.name} ({len(m.frames)} frames, {len(m.contacts)} contacts)"
                                for m in motions))
        return {'FINISHED'}


def _attach_review(context, doc, result, armatures):
    """Give an imported result the review data a solve from the panel gets.

    The reprojection errors need the clip's 2D observations: when the active
    clip annotates an actor of the result, its tracks are used; otherwise the
    overlay still draws the skeleton and the errors stay unknown.
    """
    from .. import capture_io, solve_apply
    observations = {}
    clip = _active_clip(context)
    if clip is not None:
        try:
            capture, _log = capture_io.export_capture(context.scene, clip)
            observations = {a["name"]: a.get("observations") or [] for a in capture["actors"]}
        except Exception:  # no usable annotation: review without errors
            observations = {}
    for actor in result.actors:
        arm = armatures.get(actor.name)
        if arm is None:
            continue
        one = {k: v for k, v in doc.items() if k != "actors"}
        one["actors"] = [a for a in doc["actors"] if a["name"] == actor.name]
        solve_apply.attach_review(arm, one, observations.get(actor.name), _frame_offset(context))


class VIDEOMOCAP_OT_retarget(bpy.types.Operator):
    """Key the active armature to follow a VideoMocap result by a bone map
    (Rigify, Mixamo...), compensating the difference of rest poses.

    The source is the selected VideoMocap armature (else the only one). The target's
    previous action is kept. Undoable."""

    bl_idname = "videomocap.retarget"
    bl_label = "Retarget Result"
    bl_options = {'REGISTER', 'UNDO'}

    preset: EnumProperty(name="Bone Map", items=retarget.PRESET_ITEMS, default="AUTO")
    actor: StringProperty(name="Actor", description="Source actor; empty: the selected one")
    translation_scale: FloatProperty(
        name="Translation Scale", default=0.0, min=0.0, soft_max=10.0,
        description="Scale of the root translation; 0: ratio of the hip heights")

    @staticmethod
    def _source(context, actor):
        armatures = result_import.actor_armatures()
        if actor:
            return armatures.get(actor)
        chosen = [o for o in context.selected_objects if actor_of(o) in armatures]
        if len(chosen) == 1:
            return armatures[actor_of(chosen[0])]
        return next(iter(armatures.values())) if len(armatures) == 1 else None

    @classmethod
    def poll(cls, context):
        target = context.active_object
        if target is None or target.type != 'ARMATURE':
            cls.poll_message_set("Make the character's armature the active object")
            return False
        if actor_of(target):
            cls.poll_message_set("The active armature is a VideoMocap result: make the "
                                 "character's armature active")
            return False
        if not result_import.actor_armatures():
            cls.poll_message_set("Import a VideoMocap result first")
            return False
        if context.mode not in {'OBJECT', 'POSE'}:
            cls.poll_message_set("Switch to Object or Pose Mode")
            return False
        return True

    def execute(self, context):
        source = self._source(context, self.actor)
        if source is None:
            self.report({'ERROR'}, "actor: several results are imported; select the source "
                        "armature too (or set Actor)")
            return {'CANCELLED'}
        try:
            _, log = retarget.retarget_armature(source, context.active_object, self.preset,
                                                self.translation_scale)
        except ValueError as err:
            self.report({'ERROR'}, f"preset: {err}")
            return {'CANCELLED'}
        _replay(self, log)
        return {'FINISHED'}


class _ExportResult:
    actor: StringProperty(name="Actor", description="Actor to export; empty: the active one",
                          options={'SKIP_SAVE'})

    @classmethod
    def poll(cls, context):
        return _poll_result(cls, context)

    def _armature(self, context):
        arm, why = result_armature(context, self.actor)
        if arm is None:
            self.report({'ERROR'}, f"actor: {why}")
        return arm

    def invoke(self, context, event):
        if not self.filepath:
            arm, _ = result_armature(context, self.actor)
            folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else ""
            if arm is not None:
                self.filepath = os.path.join(folder, bpy.path.clean_name(actor_of(arm))
                                             + self.default_suffix + self.filename_ext)
        return ExportHelper.invoke(self, context, event)

    def _export_loads(self, context, write):
        """Run ``write(arm, fps) -> info message`` on the actor's armature, reporting a
        bad load set (``ValueError``) or an unwritable file (``OSError``) as an error."""
        arm = self._armature(context)
        if arm is None:
            return {'CANCELLED'}
        try:
            message = write(arm, _fps(context))
        except ValueError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        except OSError as err:
            self.report({'ERROR'}, f"cannot write '{self.filepath}': {err.strerror or err}")
            return {'CANCELLED'}
        self.report({'INFO'}, message)
        return {'FINISHED'}


class _ExportLoads(_ExportResult):
    torque_lowpass_hz: FloatProperty(
        name="Low-pass Torques",
        description="Low-pass the joint torques before writing them (zero-lag Butterworth, Hz; "
                    "0: as solved, frame by frame). OpenSim's inverse dynamics usually filters its "
                    "coordinates at 6 Hz: on a recorded walk, filtered alike, the solved hip moments "
                    "correlate 0.71-0.86 with OpenSim's instead of 0.23-0.36",
        default=0.0, min=0.0, soft_max=30.0, precision=1)


class VIDEOMOCAP_OT_export_forces_csv(_ExportLoads, bpy.types.Operator, ExportHelper):
    """Write an actor's contact forces and joint torques as CSV (one row per frame,
    world frame, N and N·m). Changes no data."""

    bl_idname = "videomocap.export_forces_csv"
    bl_label = "Export Forces and Torques (CSV)"
    bl_options = {'REGISTER'}
    filename_ext = ".csv"
    default_suffix = "_loads"
    filter_glob: StringProperty(default="*.csv", options={'HIDDEN'})

    def execute(self, context):
        def write(arm, fps):
            loads = exports.lowpassed_torques(forces_io.read_loads(arm), fps, self.torque_lowpass_hz)
            exports.write_loads_csv(self.filepath, loads, fps)
            return (f"Wrote {len(loads.frames)} frames of {loads.actor} to "
                    f"{bpy.path.basename(self.filepath)}")
        return self._export_loads(context, write)


class VIDEOMOCAP_OT_export_opensim(_ExportLoads, bpy.types.Operator, ExportHelper):
    """Write an actor's ground reactions (.mot + ExternalLoads .xml) and joint moments
    (.sto) for OpenSim (Y up: converted from Blender's Z up). Changes no data."""

    bl_idname = "videomocap.export_opensim"
    bl_label = "Export OpenSim Loads (.mot/.sto)"
    bl_options = {'REGISTER'}
    filename_ext = ".mot"
    default_suffix = "_grf"
    filter_glob: StringProperty(default="*.mot;*.sto", options={'HIDDEN'})

    def execute(self, context):
        def write(arm, fps):
            loads = exports.lowpassed_torques(forces_io.read_loads(arm), fps, self.torque_lowpass_hz)
            files = exports.write_opensim(self.filepath, loads, fps)
            return "Wrote " + ", ".join(bpy.path.basename(f) for f in files)
        return self._export_loads(context, write)


class VIDEOMOCAP_OT_export_bvh(_ExportResult, bpy.types.Operator, ExportHelper):
    """Write an actor's armature animation as BVH with Blender's BVH exporter
    (the armature's Z-up space). Changes no data; the current frame is restored."""

    bl_idname = "videomocap.export_bvh"
    bl_label = "Export VideoMocap BVH"
    bl_options = {'REGISTER'}
    filename_ext = ".bvh"
    default_suffix = ""
    filter_glob: StringProperty(default="*.bvh", options={'HIDDEN'})

    def execute(self, context):
        arm = self._armature(context)
        if arm is None:
            return {'CANCELLED'}
        span = keyframes.keyed_frame_range(keyframes.assigned_fcurves(arm))
        if span is None:
            self.report({'ERROR'}, f"actor: '{arm.name}' has no keyed animation")
            return {'CANCELLED'}
        try:
            result = exports.export_bvh(context, arm, self.filepath, *span)
        except (OSError, RuntimeError) as err:
            self.report({'ERROR'}, f"cannot write '{self.filepath}': {err}")
            return {'CANCELLED'}
        if 'FINISHED' not in result:
            self.report({'ERROR'}, f"Blender's BVH exporter did not finish: {result}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Wrote frames {span[0]}..{span[1]} of {actor_of(arm)} to "
                    f"{bpy.path.basename(self.filepath)}")
        return {'FINISHED'}


def menu_import(self, context):
    """File > Import entry."""
    self.layout.operator(VIDEOMOCAP_OT_import_result.bl_idname, text="VideoMocap Result (.json)")


def menu_retarget(self, context):
    """Object > Animation entry."""
    self.layout.operator(VIDEOMOCAP_OT_retarget.bl_idname, text="Retarget VideoMocap Result")


def menu_export(self, context):
    """File > Export entries."""
    self.layout.operator(VIDEOMOCAP_OT_export_bvh.bl_idname, text="VideoMocap BVH (.bvh)")
    self.layout.operator(VIDEOMOCAP_OT_export_forces_csv.bl_idname,
                         text="VideoMocap Forces and Torques (.csv)")
    self.layout.operator(VIDEOMOCAP_OT_export_opensim.bl_idname,
                         text="VideoMocap OpenSim Loads (.mot/.sto)")


classes = (
    VIDEOMOCAP_OT_import_result,
    VIDEOMOCAP_OT_retarget,
    VIDEOMOCAP_OT_export_forces_csv,
    VIDEOMOCAP_OT_export_opensim,
    VIDEOMOCAP_OT_export_bvh,
)

register, unregister = bpy.utils.register_classes_factory(classes)
