"""The Solve, Review and Refine panels of the Clip Editor's VideoMocap tab.

They only draw: every action is an operator of ``operators/solve_ops.py``,
every setting a property of ``scene.videomocap_solve``.
"""

import bpy

from . import annotation, jobs, refine, solve_apply
from .panels import _Panel  # one tab, one poll: the Clip Editor with a clip


def _actor(context):
    return annotation.active_actor(context.edit_movieclip)


def _review(context):
    actor = _actor(context)
    if actor is None:
        return None, None
    return actor, solve_apply.review(solve_apply.result_armature(actor.name))


class VIDEOMOCAP_PT_solve(_Panel, bpy.types.Panel):
    """Run the solvers: key poses, 2D tracking, interpolation, everything."""

    bl_label = "Solve"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.videomocap_solve
        job = jobs.active_job()
        if job is not None and not job.finished:
            box = layout.box()
            box.label(text=job.title, icon='SORTTIME')
            if hasattr(box, "progress"):
                box.progress(factor=job.fraction, type='BAR', text=f"{100 * job.fraction:.0f}%")
            if job.status:
                box.label(text=job.status)
            box.operator("videomocap.cancel_job", icon='CANCEL')
            return
        col = layout.column(align=True)
        col.operator("videomocap.solve_key_poses", icon='POSE_HLT')
        track = col.operator("videomocap.track_joints", icon='TRACKER')
        track.mode = settings.track_mode
        track.limbs = settings.track_limbs
        track.points = settings.track_points
        track.segments = settings.track_segments
        col.operator("videomocap.interpolate", icon='IPO_BEZIER')
        col.operator("videomocap.solve_all", icon='PLAY')
        layout.prop(settings, "all_actors")
        outcome = jobs.last_outcome
        if outcome:
            icon = {"SUCCEEDED": 'CHECKMARK', "FAILED": 'ERROR', "CANCELLED": 'CANCEL'}.get(
                outcome.get("state"), 'INFO')
            layout.label(text=f"{outcome.get('title')}: {outcome.get('text') or outcome.get('state')}",
                         icon=icon)


class VIDEOMOCAP_PT_solve_tracking(_Panel, bpy.types.Panel):
    """Which points Track Joints follows: the actor's, whole limbs or chosen points."""

    bl_label = "Track Joints"
    bl_parent_id = "VIDEOMOCAP_PT_solve"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        settings = context.scene.videomocap_solve
        layout.prop(settings, "track_mode", expand=True)
        layout.prop(settings, "track_segments", expand=True)
        if settings.track_mode == "LIMBS":
            layout.grid_flow(columns=2, even_columns=True).prop(settings, "track_limbs", expand=True)
        elif settings.track_mode == "POINTS":
            layout.grid_flow(columns=3, even_columns=True).prop(settings, "track_points", expand=True)
        else:
            layout.label(text="The actor's Track Points (Actors panel)", icon='INFO')


class VIDEOMOCAP_PT_review(_Panel, bpy.types.Panel):
    """The solved skeleton over the video, and where it misses the 2D markers."""

    bl_label = "Review"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.videomocap_solve
        row = layout.row(align=True)
        row.prop(settings, "show_review", toggle=True)
        row.prop(settings, "show_error_lines", toggle=True)
        row.prop(settings, "show_labels", toggle=True)
        actor, rev = _review(context)
        if actor is None:
            layout.label(text="Add an actor first", icon='INFO')
            return
        if rev is None:
            layout.label(text=f"No result for {actor.name}: solve first", icon='INFO')
            return
        frames = rev.frames
        col = layout.column(align=True)
        col.label(text=f"{actor.name}: {len(frames)} frames {frames[0]}..{frames[-1]}",
                  icon='ARMATURE_DATA')
        summary = rev.summary()
        if summary is None or not summary.observed.any():
            col.label(text="No 2D markers to compare with", icon='INFO')
            return
        col.label(text=f"Reprojection: {summary.mean:.2f} px mean, {summary.max:.2f} px worst")
        frame = annotation.current_clip_frame(context.scene, context.edit_movieclip)
        i = rev.index(frame)
        if i is not None and summary.observed[i]:
            point = (rev.worst_points or [""] * len(frames))[i]
            col.label(text=f"Frame {frame}: {summary.per_frame[i]:.2f} px"
                      + (f" (worst {point})" if point else ""))
        else:
            col.label(text=f"Frame {frame}: not solved or not observed")
        layout.operator("videomocap.jump_worst_frame", icon='FRAME_NEXT')
        flow = layout.grid_flow(columns=5, even_columns=True, align=True)
        for f, value in summary.worst_frames(5):
            flow.operator("videomocap.jump_worst_frame", text=f"{f}: {value:.1f}").frame = f


class VIDEOMOCAP_PT_refine(_Panel, bpy.types.Panel):
    """Correct the result: secondary keyframes, dragged joints, segment re-solves."""

    bl_label = "Refine"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.videomocap_solve
        actor = _actor(context)
        col = layout.column(align=True)
        op = col.operator("videomocap.make_secondary_keyframe", icon='KEYFRAME_HLT')
        op.prefill = settings.prefill
        col.prop(settings, "prefill", text="")
        col = layout.column(align=True)
        col.operator("videomocap.drag_joint", icon='VIEW_PAN')
        col.prop(settings, "drag_radius_px")
        if actor is not None and len(actor.keyframes) >= 2:
            frame = annotation.current_clip_frame(context.scene, context.edit_movieclip)
            try:
                seg = refine.segment_for_frame([k.frame for k in actor.keyframes], frame)
                text = f"Re-solve Frames {seg.lo}..{seg.hi}"
            except refine.RefineError:
                text = "Re-solve Segment"
            layout.operator("videomocap.resolve_segment", text=text, icon='FILE_REFRESH')


classes = (
    VIDEOMOCAP_PT_solve,
    VIDEOMOCAP_PT_solve_tracking,
    VIDEOMOCAP_PT_review,
    VIDEOMOCAP_PT_refine,
)

register, unregister = bpy.utils.register_classes_factory(classes)
