"""The focal length of a static camera from lines marked in the scene.

* ``videomocap.add_line`` adds a line (two markers of the tracking object
  ``scene_lines.LINES_OBJECT``) of direction A or B at the current frame, to be
  moved onto an edge of the scene.
* ``videomocap.focal_from_equivalent`` sets the clip's focal length from a 35 mm
  equivalent (a phone's stated lens), switching to Static, Known Focal.
* ``videomocap.focal_from_lines`` measures the focal length from the lines
  (``solvers.keyframes.vanishing``) and writes it into the clip's camera
  (Track > Camera), switching Static, Unknown Focal to Static, Known Focal;
  with **Horizontal Edges** (``clip.videomocap.lines_horizontal``) it also keeps
  the world's up they give (``has_world_up``, ``world_up``, ``world_up_sigma_deg``),
  which the capture's ``camera.world_up`` then carries.

With a line that misses where the others of its direction meet, nothing is set
(an error naming it); a result uncertain by more than ±5 % at 1 px is set with a
warning.

Both need a movie clip; both are undoable and change nothing but the lines
object (``add_line``) or the clip's focal length, the measurement shown in the
panel (``clip.videomocap.lines_focal``, ``lines_focal_poor``), the world up and
the camera mode (``focal_from_lines``), which on bad lines stay as they were.
"""

import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty

from ...solvers.keyframes.vanishing import focal_from_lines, up_tilt_roll
from .. import annotation as ann
from .. import camera_io, capture_io, scene_lines
from .. import conversions as conv
from .annotation_ops import _ClipOperator, frame_or_current

STATIC_MODES = ("STATIC_UNKNOWN_FOCAL", "STATIC_KNOWN")
# the up's stated uncertainty, at least: the lines' edges are only so level in a real room
WORLD_UP_MIN_SIGMA_DEG = 0.2
DISTORTED_ROUNDS = 30        # readings of the lines through a distorted lens, at most


def _static_camera_poll(cls, context):
    """A clip operator's poll for a static camera mode, saying why not."""
    if not _ClipOperator.poll.__func__(cls, context):
        return False
    if context.scene.videomocap.camera_mode not in STATIC_MODES:
        cls.poll_message_set("For a static camera: set Camera to Static, Unknown Focal or "
                             "Static, Known Focal (a solved or posed camera has its own lens)")
        return False
    return True


class VIDEOMOCAP_OT_add_line(_ClipOperator, bpy.types.Operator):
    """Add a scene line of direction A or B at the current frame: two selected markers
    to move onto a straight edge (G). Requires a movie clip; does not change the frame"""

    bl_idname = "videomocap.add_line"
    bl_label = "Add Line"
    bl_description = ("Add two markers for a straight edge of the scene along direction A or B "
                      "(two perpendicular directions, e.g. a floor's edges); move them onto the edge")

    direction: EnumProperty(name="Direction", items=[
        ("A", "A", "The first direction, e.g. the floor's lengthwise edges"),
        ("B", "B", "The direction at right angles to A, e.g. the floor's crosswise edges"),
    ])
    frame: IntProperty(name="Frame", default=0, min=0, description="Clip frame (0: the current frame)")

    def execute(self, context):
        clip = capture_io.active_clip(context)
        try:
            frame = ann.check_frame(clip, frame_or_current(context, clip, self.frame), "frame")
            name = scene_lines.add_line(clip, self.direction, frame)
        except (ann.AnnotationError, scene_lines.LinesError) as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        self.report({'INFO'}, f"line {name} added at frame {frame}: move its two markers "
                    f"({name}.start, {name}.end) onto a straight edge along direction {self.direction}")
        return {'FINISHED'}


class VIDEOMOCAP_OT_focal_from_lines(_ClipOperator, bpy.types.Operator):
    """Measure the focal length from the scene lines (two or more of each direction) and
    set it as the clip's focal length (Static, Known Focal). Requires a movie clip and a
    static camera mode; does not change the frame or any annotation"""

    bl_idname = "videomocap.focal_from_lines"
    bl_label = "Focal Length from Lines"
    bl_description = ("Measure the focal length where the marked lines of the two directions "
                      "meet (their vanishing points) and use it as the clip's known focal length")

    frame: IntProperty(name="Frame", default=0, min=0,
                       description="Clip frame whose markers are read (0: the current frame)")

    @classmethod
    def poll(cls, context):
        if not _static_camera_poll(cls, context):
            return False
        clip = capture_io.active_clip(context)
        na, nb = scene_lines.line_counts(clip, ann.current_clip_frame(context.scene, clip))
        if na < 2 or nb < 2:
            cls.poll_message_set(f"Mark at least 2 lines of each direction (now A {na}, B {nb}): "
                                 "Add Line A / Add Line B")
            return False
        return True

    def execute(self, context):
        clip = capture_io.active_clip(context)
        settings = context.scene.videomocap
        tcam = clip.tracking.camera
        try:
            width, height = camera_io.clip_size(clip)
            frame = frame_or_current(context, clip, self.frame)
            focal0, principal = conv.tracking_camera_intrinsics(tcam, width, height)
            lens = conv.lens_from_tracking_camera(tcam, width, height)
            result = None
            # undistortion depends on the focal length: with a distorted lens
            # read the lines again at the measured one until it settles
            for _ in range(1 if conv.lens_is_ideal(lens) else DISTORTED_ROUNDS):
                lines_a, lines_b = scene_lines.read_lines_px(clip, frame, lens)
                result = focal_from_lines(lines_a, lines_b, principal, sigma_px=1.0,
                                          line_names=scene_lines.line_names(clip, frame))
                if result.focal_px is None:
                    break
                settled = abs(result.focal_px / lens.focal - 1.0) < 1e-5
                lens = lens._replace(focal=result.focal_px)
                if settled:
                    break
        except (scene_lines.LinesError, camera_io.CameraError, ValueError) as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        if result.focal_px is None:
            self.report({'ERROR'}, f"focal length not measured: {result.message}")
            return {'CANCELLED'}
        # a line that does not meet its direction's others: the number would
        # only mislead the solve
        if result.misfits:
            self.report({'ERROR'}, f"focal length not set: {result.message}")
            return {'CANCELLED'}
        conv.set_tracking_camera_intrinsics(tcam, result.focal_px, principal, height)
        data = clip.videomocap
        data.lines_focal = f"{result.focal_px:.0f} px, ±{100 * result.rel_std:.1f} % at 1 px"
        data.lines_focal_poor = result.status == "poor"
        data.has_world_up = bool(data.lines_horizontal)
        if data.has_world_up:
            data.world_up = tuple(float(x) for x in result.up_camera)
            data.world_up_sigma_deg = max(float(result.up_std_deg), WORLD_UP_MIN_SIGMA_DEG)
        was = settings.camera_mode
        settings.camera_mode = "STATIC_KNOWN"
        mm = tcam.focal_length
        text = (f"{result.message}; set as the clip's focal length ({mm:.1f} mm on its "
                f"{tcam.sensor_width:g} mm sensor, was {focal0:.0f} px)")
        if was != "STATIC_KNOWN":
            text += "; Camera is now Static, Known Focal"
        if data.has_world_up:
            tilt, roll = (math.degrees(a) for a in up_tilt_roll(result.up_camera))
            text += (f"; camera tilt {tilt:.1f}°, roll {roll:.1f}° (±{data.world_up_sigma_deg:.1f}°), "
                     "given to the solver")
        self.report({'WARNING'} if result.status == "poor" else {'INFO'}, text)
        return {'FINISHED'}


class VIDEOMOCAP_OT_focal_from_equivalent(_ClipOperator, bpy.types.Operator):
    """Set the clip's focal length from the lens's 35 mm equivalent (what phones record
    in the video's metadata and show in their camera app), for a static camera (Static,
    Known Focal). Requires a movie clip; changes only the clip's focal length and the
    camera mode"""

    bl_idname = "videomocap.focal_from_equivalent"
    bl_label = "Focal Length from 35 mm Equivalent"
    bl_description = ("Use a 35 mm-equivalent focal length (a phone's main camera is 24-28 mm) "
                      "as the clip's known focal length, converted on the frame's diagonal")

    equivalent_mm: FloatProperty(
        name="35 mm Equivalent", default=26.0, min=5.0, max=1000.0, precision=1,
        description="The lens's focal length in 35 mm (full-frame) terms, as the phone or camera "
                    "states it; its angle of view is taken on the frame's diagonal")

    @classmethod
    def poll(cls, context):
        return _static_camera_poll(cls, context)

    from_video: BoolProperty(
        name="From the Video", default=False, options={'SKIP_SAVE'},
        description="Use the 35 mm equivalent the video file states (iPhones from iOS 26 write it) "
                    "instead of 35 mm Equivalent; an error when the file states none")

    def invoke(self, context, event):
        lens = camera_io.stated_lens(capture_io.active_clip(context))
        if lens.equivalent_mm is not None:
            self.equivalent_mm = lens.equivalent_mm
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "equivalent_mm")
        lens = camera_io.stated_lens(capture_io.active_clip(context))
        if lens.equivalent_mm is not None:
            layout.label(text=f"The video states {lens.equivalent_mm:g} mm", icon='CHECKMARK')
            if lens.describe():
                layout.label(text=lens.describe())
        else:
            layout.label(text="The video states no lens: see the camera app", icon='INFO')

    def execute(self, context):
        clip = capture_io.active_clip(context)
        settings = context.scene.videomocap
        tcam = clip.tracking.camera
        if self.from_video:
            lens = camera_io.stated_lens(clip)
            if lens.equivalent_mm is None:
                self.report({'ERROR'}, lens.note + "; enter the 35 mm equivalent by hand")
                return {'CANCELLED'}
            self.equivalent_mm = lens.equivalent_mm
        try:
            width, height = camera_io.clip_size(clip)
            focal0, principal = conv.tracking_camera_intrinsics(tcam, width, height)
            focal = conv.focal_px_from_35mm_equivalent(self.equivalent_mm, width, height)
        except (camera_io.CameraError, ValueError) as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        conv.set_tracking_camera_intrinsics(tcam, focal, principal, height)
        was = settings.camera_mode
        settings.camera_mode = "STATIC_KNOWN"
        text = (("the video's stated " if self.from_video else "")
                + f"{self.equivalent_mm:g} mm equivalent on {width} x {height}: {focal:.0f} px "
                f"({tcam.focal_length:.1f} mm on the clip's {tcam.sensor_width:g} mm sensor, was "
                f"{focal0:.0f} px)")
        if was != "STATIC_KNOWN":
            text += "; Camera is now Static, Known Focal"
        self.report({'INFO'}, text)
        return {'FINISHED'}


classes = (VIDEOMOCAP_OT_add_line, VIDEOMOCAP_OT_focal_from_lines, VIDEOMOCAP_OT_focal_from_equivalent)

register, unregister = bpy.utils.register_classes_factory(classes)
