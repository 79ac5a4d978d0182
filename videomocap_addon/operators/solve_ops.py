"""Solve, review and refine operators (Clip Editor, VideoMocap tab).

Solving runs ``python -m solvers`` in a subprocess (:mod:`..jobs`): invoked
from the UI an operator is modal, driven by a window-manager timer, with a
progress bar in the status bar (and the cursor's progress), the step in the
area header, and Esc to cancel; run from a script or in background mode
(``execute``) it waits for the job.  Either way the scene changes only when
the job succeeded, in one undoable step; a failed or cancelled job changes
nothing and the previous result stays.  The solvers' messages are replayed
with ``self.report`` at the end.

Operators:

* ``videomocap.solve_key_poses``: key poses only (``reconstruct --stage keyframes``);
* ``videomocap.track_joints``: 2D tracking of chosen points or limbs between keyframes;
* ``videomocap.interpolate``: key poses and physics interpolation (``reconstruct``);
* ``videomocap.solve_all``: track, then reconstruct;
* ``videomocap.resolve_segment``: re-solve the segment(s) around a frame; with a
  physics result this is a request to the long-lived solver process
  (``jobs.ServerJob``), warm-started from the result with its bone lengths held, and
  the solver returns the whole motion with only the segment replaced; a key-poses
  result re-solves its key poses through the command line and merges them;
* ``videomocap.make_secondary_keyframe``: make a frame a keyframe, pre-filled;
* ``videomocap.drag_joint``: drag a reprojected joint to correct it (a "drag"
  observation), then re-solve its segment;
* ``videomocap.jump_worst_frame``: go to the frame of largest reprojection error;
* ``videomocap.cancel_job``: cancel the running job (as Esc).

Context contract: all need the clip being edited (Clip Editor) or the scene's
active clip, and ``context.scene`` / ``context.view_layer``; importing a
result leaves Object Mode.
"""

import json
import os
import shutil

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatVectorProperty, IntProperty, StringProperty

from ...solvers import formats, names
from .. import annotation, capture_io, jobs, props_solve, refine, solve_apply
from . import annotation_ops
from .. import conversions as conv

_TIMER_S = 0.1


def _replay(operator, log):
    for level, message in log:
        if message:
            operator.report({level}, message)


def _active_clip(context):
    return capture_io.active_clip(context)


def _poll_clip_actor(cls, context):
    clip = _active_clip(context)
    if clip is None:
        cls.poll_message_set("Open a movie clip in the Clip Editor first")
        return None
    if annotation.active_actor(clip) is None:
        cls.poll_message_set("Add an actor first (VideoMocap > Actors)")
        return None
    return clip


def _poll_no_job(cls):
    job = jobs.active_job()
    if job is not None and not job.finished:
        cls.poll_message_set(f"'{job.title}' is running: wait for it, or press Esc to cancel it")
        return False
    return True


def _poll_review(cls, context):
    clip = _poll_clip_actor(cls, context)
    if clip is None:
        return None
    actor = annotation.active_actor(clip)
    if solve_apply.review(solve_apply.result_armature(actor.name)) is None:
        cls.poll_message_set(f"Actor '{actor.name}' has no solved result yet: run Key Poses or "
                             "Interpolate first")
        return None
    return clip


def _current_frame(context, clip, frame):
    return int(frame) if frame > 0 else annotation.current_clip_frame(context.scene, clip)


def _record(job):
    jobs.last_outcome.clear()
    summary = next((o.summary for o in reversed(job.outcomes) if o.summary), "")
    jobs.last_outcome.update(title=job.title, state=job.state,
                             text=job.error or job.without_workdir(summary))


class _ProgressUI:
    """Status-bar progress bar, cursor progress and area header of a running job."""

    def __init__(self, context, job):
        self.job = job
        self.wm = context.window_manager
        self.window = context.window
        self.workspace = context.workspace
        self.area = context.area

        # A plain function: Blender calls it as the status bar header's draw method
        # (a bound method is not found as one).
        def draw_status(header, _context):
            layout = header.layout
            layout.label(text=job.title, icon='SORTTIME')
            if hasattr(layout, "progress"):
                layout.progress(factor=job.fraction, type='BAR', text=f"{100 * job.fraction:.0f}%")
            layout.label(text=job.status[:80] if job.status else "")
            layout.label(text="Cancel", icon='EVENT_ESC')

        self._draw_status = draw_status

    def begin(self):
        self.wm.progress_begin(0.0, 1.0)
        self.update()

    def update(self):
        self.wm.progress_update(self.job.fraction)
        try:
            if self.workspace is not None:
                self.workspace.status_text_set(self._draw_status)
            if self.area is not None:
                self.area.header_text_set(self.job.headline())
                self.area.tag_redraw()
        except ReferenceError:  # the area or workspace went away (screen change)
            self.area = None

    def end(self):
        self.wm.progress_end()
        try:
            if self.workspace is not None:
                self.workspace.status_text_set(None)
            if self.area is not None:
                self.area.header_text_set(None)
                self.area.tag_redraw()
        except ReferenceError:
            pass


def finish_job(operator, context, job, plan):
    """Apply a finished job (when it succeeded), replay its messages; return the operator result."""
    try:
        if job.state == jobs.SUCCEEDED:
            try:
                log = solve_apply.apply(context, job, plan)
            except solve_apply.ApplyError as err:
                job.state, job.error = jobs.FAILED, f"{job.title}: {err}"
                _replay(operator, job.report_lines())
                return {'CANCELLED'}
            _replay(operator, job.report_lines() + log)
            return {'FINISHED'}
        _replay(operator, job.report_lines())
        return {'CANCELLED'}
    finally:
        _record(job)
        job.cleanup()
        jobs.release_job(job)


def run_now(operator, context, kind, clip, actors, **kwargs):
    """Prepare, run (blocking) and apply a job; return the operator result."""
    return _run_blocking(operator, context,
                         lambda: solve_apply.prepare(context, kind, clip, actors, **kwargs))


def _run_blocking(operator, context, prepare):
    """Run ``prepare()``'s job to its end in this process and apply it."""
    try:
        job, plan, log = prepare()
    except solve_apply.ApplyError as err:
        operator.report({'ERROR'}, str(err))
        return {'CANCELLED'}
    _replay(operator, log)
    try:
        jobs.start_job(job)
    except jobs.JobError as err:
        job.cleanup()
        operator.report({'ERROR'}, str(err))
        return {'CANCELLED'}
    jobs.run_blocking(job)
    return finish_job(operator, context, job, plan)


def _export_actor(context, clip, actor_name):
    try:
        doc, log = capture_io.export_capture(context.scene, clip)
        if actor_name not in {a["name"] for a in doc["actors"]}:
            raise solve_apply.ApplyError(f"clip '{clip.name}' has no actor '{actor_name}'")
        doc["actors"] = [a for a in doc["actors"] if a["name"] == actor_name]
        return capture_io.validate(doc), log
    except capture_io.CaptureError as err:
        raise solve_apply.ApplyError(str(err)) from err


def prepare_segment(context, clip, actor_name, frame):
    """The job re-solving the segment(s) around clip ``frame`` of one actor (not started).

    With a physics result over every frame: a :class:`jobs.ServerJob` for the long-lived
    solver, whose output is the whole motion (bone lengths held, only the segment's
    frames new), imported as it is.  Otherwise (key poses only) the command-line job of
    ``solve_apply.prepare(..., "SEGMENT")``, merged on success.  The scene is not changed.

    Returns
    -------
    job, plan, log
        As :func:`solve_apply.prepare`.

    Raises
    ------
    solve_apply.ApplyError
        No result to refine, a frame outside the keyframes, an export error.
    """
    arm = solve_apply.result_armature(actor_name)
    rev = solve_apply.review(arm)
    if rev is None:
        raise solve_apply.ApplyError(f"actor '{actor_name}' has no result to refine: solve it "
                                     "first (Key Poses or Interpolate)")
    capture, log = _export_actor(context, clip, actor_name)
    if not refine.can_warm_start(rev.motion, capture["actors"][0]["keyframes"]):
        job, plan, more = solve_apply.prepare(context, "SEGMENT", clip, [actor_name], frame=frame)
        return job, plan, log + more
    folder = jobs.new_workdir("videomocap-refine-")
    try:
        capture_path = os.path.join(folder, "capture.json")
        previous_path = os.path.join(folder, "previous.json")
        output = os.path.join(folder, "result.json")
        request, segment = refine.warm_request(capture, actor_name, frame, capture_path,
                                               previous_path, output,
                                               mu=context.scene.videomocap.friction_mu,
                                               force_rate=solve_apply.force_rate(context.scene.videomocap),
                                               soft_ends=solve_apply.soft_ends(context.scene.videomocap))
        # compact JSON: these files are read by the solver only, and a long clip's
        # indented text takes a noticeable part of a re-solve to write
        formats.write_text_atomic(capture_path, json.dumps(capture, separators=(",", ":")))
        formats.write_text_atomic(previous_path, str(arm[solve_apply.RESULT_PROP]))
    except refine.RefineError as err:
        shutil.rmtree(folder, ignore_errors=True)
        raise solve_apply.ApplyError(str(err)) from err
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    # the solver's output replaces the actor's result as a whole solve's does
    plan = solve_apply.Plan("INTERPOLATE", clip.name, [actor_name], capture, result_path=output,
                            segment=segment)
    job = jobs.ServerJob(request, folder, output, title=solve_apply.TITLES["SEGMENT"],
                         label=f"Re-solve {segment.label}")
    return job, plan, log


def run_segment_now(operator, context, clip, actor_name, frame):
    """Prepare, run (blocking) and apply a segment re-solve; return the operator result."""
    return _run_blocking(operator, context,
                         lambda: prepare_segment(context, clip, actor_name, frame))


class _JobOperator:
    """A solver job: modal with progress from the UI, blocking from scripts."""

    bl_options = {'REGISTER', 'UNDO'}
    kind = None

    actor: StringProperty(name="Actor", options={'SKIP_SAVE'},
                          description="Actor to solve; empty: the active actor (or every actor "
                                      "when All Actors is on)")

    @classmethod
    def poll(cls, context):
        return _poll_clip_actor(cls, context) is not None and _poll_no_job(cls)

    def _actors(self, context, clip):
        if self.actor:
            return [self.actor]
        if context.scene.videomocap_solve.all_actors and self.kind != "SEGMENT":
            return [a.name for a in clip.videomocap.actors]
        actor = annotation.active_actor(clip)
        return [actor.name] if actor is not None else []

    def _job_args(self, context, clip):
        return {}

    def _prepare(self, context):
        clip = _active_clip(context)
        try:
            args = self._job_args(context, clip)
            job, plan, log = solve_apply.prepare(context, self.kind, clip,
                                                 self._actors(context, clip), **args)
        except (solve_apply.ApplyError, ValueError) as err:
            self.report({'ERROR'}, str(err))
            return None
        _replay(self, log)
        return job, plan

    def execute(self, context):
        clip = _active_clip(context)
        try:
            args = self._job_args(context, clip)
        except ValueError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        return run_now(self, context, self.kind, clip, self._actors(context, clip), **args)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        prepared = self._prepare(context)
        if prepared is None:
            return {'CANCELLED'}
        self._job, self._plan = prepared
        try:
            jobs.start_job(self._job)
        except jobs.JobError as err:
            self._job.cleanup()
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        wm = context.window_manager
        self._timer = wm.event_timer_add(_TIMER_S, window=context.window)
        wm.modal_handler_add(self)
        self._ui = _ProgressUI(context, self._job)
        self._ui.begin()
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS' and not job.finished:
            job.cancel()
            self._ui.update()
            return {'RUNNING_MODAL'}
        if event.type == 'TIMER':  # any timer: polling more often does no harm
            finished = job.poll() or job.state != jobs.RUNNING
            self._ui.update()
            if finished:
                self._stop(context)
                return finish_job(self, context, job, self._plan)
        return {'PASS_THROUGH'}

    def _stop(self, context):
        try:
            context.window_manager.event_timer_remove(self._timer)
        except (ReferenceError, ValueError):
            pass  # the window went away with its timers (file load, window closed)
        self._ui.end()

    def cancel(self, context):
        # Blender ends the operator itself (file load, window closed): stop the solver.
        self._job.cancel(wait=True, grace_s=1.0)
        self._stop(context)
        _record(self._job)
        self._job.cleanup()
        jobs.release_job(self._job)


class VIDEOMOCAP_OT_solve_key_poses(_JobOperator, bpy.types.Operator):
    """Reconstruct the 3D poses at the keyframes (bone lengths, camera, key poses) and
    import them as the actor's armature, keyed at the keyframes.

    Needs a movie clip and an actor with annotated keyframes; runs in the background
    (Esc cancels and changes nothing). Undoable"""

    bl_idname = "videomocap.solve_key_poses"
    bl_label = "Key Poses"
    kind = "KEYFRAMES"


class VIDEOMOCAP_OT_track_joints(_JobOperator, bpy.types.Operator):
    """Track the chosen points (or every point of the chosen limbs) in 2D between the
    keyframes; the tracked positions become non-keyed markers (annotations are kept).

    Needs a movie clip with its video file and an actor; runs in the background
    (Esc cancels and changes nothing). Undoable"""

    bl_idname = "videomocap.track_joints"
    bl_label = "Track Joints"
    kind = "TRACK"

    mode: EnumProperty(name="Track", items=props_solve.TRACK_MODE_ITEMS, default="ACTOR")
    limbs: EnumProperty(name="Limbs", items=props_solve.LIMB_ITEMS, options={'ENUM_FLAG'},
                        default=set(names.LIMBS))
    points: EnumProperty(name="Points", items=props_solve.POINT_ITEMS, options={'ENUM_FLAG'},
                         default=set(names.POINTS))
    segments: EnumProperty(name="Segments", items=props_solve.TRACK_SEGMENT_ITEMS, default="ALL")

    def _job_args(self, context, clip):
        args = {}
        if self.segments == "CURRENT":
            args["track_frame"] = annotation.current_clip_frame(context.scene, clip)
        if self.mode == "ACTOR":
            return args
        chosen = solve_apply.points_of_limbs(sorted(self.limbs)) if self.mode == "LIMBS" else \
            [p for p in names.POINTS if p in self.points]
        if not chosen:
            raise ValueError("no point to track: choose at least one "
                             + ("limb" if self.mode == "LIMBS" else "point"))
        args["track_points"] = {a: chosen for a in self._actors(context, clip)}
        return args


class VIDEOMOCAP_OT_interpolate(_JobOperator, bpy.types.Operator):
    """Reconstruct the whole motion: key poses, then the physically based motion between
    them (joint torques, contact forces); import it as the actor's keyed armature and
    force arrows, replacing the actor's previous result.

    Needs a movie clip and an actor with keyframes and 2D tracks; runs in the background
    (Esc cancels and changes nothing). Undoable"""

    bl_idname = "videomocap.interpolate"
    bl_label = "Interpolate"
    kind = "INTERPOLATE"


class VIDEOMOCAP_OT_solve_all(_JobOperator, bpy.types.Operator):
    """Track the actor's Track Points between the keyframes, then reconstruct the motion
    (with physics unless Solver > Physics is off) and import it.

    Needs a movie clip with its video file and an actor; runs in the background (Esc
    cancels and changes nothing: no marker and no result is written). Undoable"""

    bl_idname = "videomocap.solve_all"
    bl_label = "Solve All"
    kind = "ALL"


class VIDEOMOCAP_OT_resolve_segment(_JobOperator, bpy.types.Operator):
    """Re-solve only the keyframe segment around a frame (both segments of a keyframe)
    from the current annotation, and merge it into the actor's result.

    Needs the active actor's solved result; the camera and world frame of that result are
    kept. Runs in the background (Esc cancels and changes nothing). Undoable"""

    bl_idname = "videomocap.resolve_segment"
    bl_label = "Re-solve Segment"
    kind = "SEGMENT"

    frame: IntProperty(name="Frame", default=0, min=0, options={'SKIP_SAVE'},
                       description="Clip frame whose segment is re-solved; 0: the current frame")

    @classmethod
    def poll(cls, context):
        return _poll_review(cls, context) is not None and _poll_no_job(cls)

    def _job_args(self, context, clip):
        return {"frame": _current_frame(context, clip, self.frame)}

    def _prepare(self, context):
        clip = _active_clip(context)
        actors = self._actors(context, clip)
        if not actors:
            self.report({'ERROR'}, f"clip '{clip.name}' has no actor: add one in VideoMocap > Actors")
            return None
        try:
            job, plan, log = prepare_segment(context, clip, actors[0],
                                             _current_frame(context, clip, self.frame))
        except (solve_apply.ApplyError, ValueError) as err:
            self.report({'ERROR'}, str(err))
            return None
        _replay(self, log)
        return job, plan

    def execute(self, context):
        clip = _active_clip(context)
        actors = self._actors(context, clip)
        if not actors:
            self.report({'ERROR'}, f"clip '{clip.name}' has no actor: add one in VideoMocap > Actors")
            return {'CANCELLED'}
        return run_segment_now(self, context, clip, actors[0], _current_frame(context, clip, self.frame))


class VIDEOMOCAP_OT_cancel_job(bpy.types.Operator):
    """Cancel the running solver job (as Esc); the scene stays as it was"""

    bl_idname = "videomocap.cancel_job"
    bl_label = "Cancel Solve"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        job = jobs.active_job()
        if job is None or job.finished:
            cls.poll_message_set("No solver job is running")
            return False
        return True

    def execute(self, context):
        jobs.active_job().cancel()
        return {'FINISHED'}


class VIDEOMOCAP_OT_jump_worst_frame(bpy.types.Operator):
    """Go to the frame where the active actor's reprojected joints are farthest from the
    2D markers (or to a given frame of the result).

    Needs the active actor's solved result; changes only the current frame"""

    bl_idname = "videomocap.jump_worst_frame"
    bl_label = "Jump to Worst Frame"
    bl_options = {'REGISTER'}

    frame: IntProperty(name="Frame", default=0, min=0, options={'SKIP_SAVE'},
                       description="Clip frame to go to; 0: the worst frame")

    @classmethod
    def poll(cls, context):
        return _poll_review(cls, context) is not None

    def execute(self, context):
        clip = _active_clip(context)
        actor = annotation.active_actor(clip)
        rev = solve_apply.review(solve_apply.result_armature(actor.name))
        frame = self.frame
        if frame == 0:
            summary = rev.summary() if rev is not None else None
            frame = summary.worst_frame if summary is not None else None
            if frame is None:
                self.report({'ERROR'}, f"actor '{actor.name}': no frame of the result has a 2D "
                            "marker to compare with: re-solve from the clip")
                return {'CANCELLED'}
            worst = summary.per_frame[rev.index(frame)]
            point = (rev.worst_points or [""] * len(rev.frames))[rev.index(frame)]
            self.report({'INFO'}, f"Frame {frame}: {worst:.2f} px mean"
                        + (f", worst point {point}" if point else ""))
        # assigned as well as evaluated, so the Clip Editor shows that frame's image
        annotation_ops.go_to_clip_frame(context.scene, clip, frame)
        return {'FINISHED'}


class VIDEOMOCAP_OT_make_secondary_keyframe(bpy.types.Operator):
    """Make the current frame a keyframe of the active actor (paper §5.3), its points
    pre-filled from the tracks or the reprojected result, so that you correct them;
    then re-solve its two segments (Re-solve Segment).

    Needs a movie clip and an actor; keyed markers already at the frame are kept.
    Undoable"""

    bl_idname = "videomocap.make_secondary_keyframe"
    bl_label = "Make Secondary Keyframe"
    bl_options = {'REGISTER', 'UNDO'}

    frame: IntProperty(name="Frame", default=0, min=0, options={'SKIP_SAVE'},
                       description="Clip frame to make a keyframe; 0: the current frame")
    prefill: EnumProperty(name="Pre-fill", items=props_solve.PREFILL_ITEMS, default="AUTO")
    resolve: BoolProperty(name="Re-solve Now", default=False,
                          description="Re-solve the keyframe's two segments right away "
                                      "(off: annotate it first, then Re-solve Segment)")

    @classmethod
    def poll(cls, context):
        return _poll_clip_actor(cls, context) is not None

    def execute(self, context):
        clip = _active_clip(context)
        try:
            actor, _obj = annotation.require_actor(clip)
            frame = _current_frame(context, clip, self.frame)
            _key, created = annotation.mark_keyframe(clip, actor, frame)
        except annotation.AnnotationError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        counts = solve_apply.prefill_keyframe(clip, actor, frame, self.prefill) if created \
            else {"tracks": 0, "result": 0}
        if created:
            self.report({'INFO'}, f"Frame {frame} is a keyframe of '{actor.name}': "
                        f"{counts['tracks']} point(s) from the tracks, {counts['result']} from "
                        "the result; correct them, then Re-solve Segment")
        else:
            self.report({'INFO'}, f"Frame {frame} already is a keyframe of '{actor.name}'")
        if self.resolve:
            if bpy.app.background or context.window is None:
                status = run_segment_now(self, context, clip, actor.name, frame)
                return {'FINISHED'} if created else status
            bpy.ops.videomocap.resolve_segment('INVOKE_DEFAULT', frame=frame, actor=actor.name)
        return {'FINISHED'} if created else {'CANCELLED'}


class VIDEOMOCAP_OT_drag_joint(bpy.types.Operator):
    """Drag a joint of the reprojected skeleton to where it really is: writes a keyed
    marker on the point's track at this frame (a "drag" observation, or the keyframe's
    annotation on a keyframe), then re-solves only the affected segment.

    Interactive in the Clip Editor's image (click a joint, drag, release; Esc or
    right-click cancels); from a script give point, frame and co. Needs the active
    actor's result for the interactive use. Undoable"""

    bl_idname = "videomocap.drag_joint"
    bl_label = "Drag Joint"
    bl_options = {'REGISTER', 'UNDO'}

    point: EnumProperty(name="Point", items=props_solve.POINT_ITEMS, default="pelvis")
    frame: IntProperty(name="Frame", default=0, min=0, options={'SKIP_SAVE'},
                       description="Clip frame; 0: the current frame")
    co: FloatVectorProperty(name="Position", size=2, default=(0.5, 0.5), soft_min=0.0, soft_max=1.0,
                            description="Where the joint is, in marker coordinates "
                                        "(0..1, origin at the image's bottom-left)")
    resolve: BoolProperty(name="Re-solve", default=True,
                          description="Re-solve the affected segment after the drag")

    @classmethod
    def poll(cls, context):
        return _poll_clip_actor(cls, context) is not None and _poll_no_job(cls)

    def _commit(self, context, clip, actor, obj, frame):
        old = annotation.point_state(obj, self.point, frame)
        try:
            annotation.place_point(clip, obj, self.point, frame, tuple(self.co))
        except annotation.AnnotationError as err:
            self.report({'ERROR'}, str(err))
            return False
        kind = "keyframe annotation" if annotation.find_keyframe(actor, frame) >= 0 else \
            "drag observation"
        self.report({'INFO'}, f"{self.point} at frame {frame}: {kind} (was {old})")
        return True

    def execute(self, context):
        clip = _active_clip(context)
        try:
            actor, obj = annotation.require_actor(clip)
            frame = annotation.check_frame(clip, _current_frame(context, clip, self.frame), "frame")
        except annotation.AnnotationError as err:
            self.report({'ERROR'}, str(err))
            return {'CANCELLED'}
        if not self._commit(context, clip, actor, obj, frame):
            return {'CANCELLED'}
        if self.resolve:
            run_segment_now(self, context, clip, actor.name, frame)
        return {'FINISHED'}

    # ------------------------------------------------------------ interactive

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        from .. import overlay_review
        clip = _active_clip(context)
        area = context.area
        if area is None or area.type != 'CLIP_EDITOR':
            self.report({'ERROR'}, "Drag Joint works in the Clip Editor: run it there")
            return {'CANCELLED'}
        region = next((r for r in area.regions if r.type == 'WINDOW'), None)
        actor = annotation.active_actor(clip)
        rev = solve_apply.review(solve_apply.result_armature(actor.name))
        frame = annotation.current_clip_frame(context.scene, clip)
        co = solve_apply.reprojected_markers(clip, rev, frame) if rev is not None else None
        if region is None or co is None:
            self.report({'ERROR'}, f"actor '{actor.name}' has no solved pose at frame {frame}: "
                        "go to a solved frame (or solve first)")
            return {'CANCELLED'}
        self._area, self._region, self._clip, self._frame = area, region, clip, frame
        self._joints = co
        self._grabbed = None
        overlay_review.drag_state.update(area=area.as_pointer(), hover=None, point=None, co=None)
        context.window_manager.modal_handler_add(self)
        area.header_text_set("Drag Joint: click a joint of the reprojected skeleton and drag it; "
                             "Esc / right-click cancels")
        area.tag_redraw()
        return {'RUNNING_MODAL'}

    def _mouse_view(self, event):
        r = self._region
        x, y = event.mouse_x - r.x, event.mouse_y - r.y
        return (x, y), r.view2d.region_to_view(x, y)

    def _nearest(self, context, mouse):
        best, best_d = None, float(context.scene.videomocap_solve.drag_radius_px)
        v2d = self._region.view2d
        for j, (x, y) in enumerate(self._joints):
            if x != x:  # NaN: behind the camera
                continue
            px, py = v2d.view_to_region(float(x), float(y), clip=False)
            d = ((px - mouse[0]) ** 2 + (py - mouse[1]) ** 2) ** 0.5
            if d <= best_d:
                best, best_d = names.POINTS[j], d
        return best

    def _end(self, context):
        from .. import overlay_review
        overlay_review.drag_state.clear()
        try:
            self._area.header_text_set(None)
            self._area.tag_redraw()
        except ReferenceError:
            pass

    def modal(self, context, event):
        from .. import overlay_review
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS':
            self._end(context)
            return {'CANCELLED'}
        if event.type in {'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE', 'LEFTMOUSE'}:
            mouse, view = self._mouse_view(event)
            inside = 0 <= mouse[0] < self._region.width and 0 <= mouse[1] < self._region.height
            if event.type == 'LEFTMOUSE' and event.value == 'PRESS' and inside:
                self._grabbed = self._nearest(context, mouse)
                if self._grabbed is None:
                    self.report({'WARNING'}, "No joint near the mouse: click on a reprojected joint")
            if self._grabbed is not None:
                overlay_review.drag_state.update(point=self._grabbed, co=tuple(view))
            else:
                overlay_review.drag_state.update(hover=self._nearest(context, mouse) if inside else None)
            self._area.tag_redraw()
            if event.type == 'LEFTMOUSE' and event.value == 'RELEASE' and self._grabbed is not None:
                self.point, self.co, self.frame = self._grabbed, view, self._frame
                self._end(context)
                actor, obj = annotation.require_actor(self._clip)
                if not self._commit(context, self._clip, actor, obj, self._frame):
                    return {'CANCELLED'}
                if self.resolve:
                    bpy.ops.videomocap.resolve_segment('INVOKE_DEFAULT', frame=self._frame,
                                                       actor=actor.name)
                return {'FINISHED'}
            return {'RUNNING_MODAL'}
        return {'PASS_THROUGH'}


classes = (
    VIDEOMOCAP_OT_solve_key_poses,
    VIDEOMOCAP_OT_track_joints,
    VIDEOMOCAP_OT_interpolate,
    VIDEOMOCAP_OT_solve_all,
    VIDEOMOCAP_OT_resolve_segment,
    VIDEOMOCAP_OT_cancel_job,
    VIDEOMOCAP_OT_jump_worst_frame,
    VIDEOMOCAP_OT_make_secondary_keyframe,
    VIDEOMOCAP_OT_drag_joint,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    """Register the operators and the job runner's file-load guard."""
    _register_classes()
    jobs.register()


def unregister():
    """Stop any running job, then unregister the operators."""
    jobs.unregister()
    _unregister_classes()
