"""Solve, review and refine settings of a scene: ``scene.videomocap_solve``.

Only user choices live here (what to track, what the overlay shows); a running
job's state is kept in :mod:`.jobs` (memory only), so that a saved file never
believes a job is running.
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, PointerProperty

from ..solvers import names

LIMB_ITEMS = [(limb, limb.replace(".", " ").title().replace(" L", " Left").replace(" R", " Right"),
               "Bones " + ", ".join(bones)) for limb, bones in names.LIMBS.items()]
POINT_ITEMS = [(p, p, f"Skeleton point {p}") for p in names.POINTS]
TRACK_MODE_ITEMS = [
    ("ACTOR", "Actor's Points", "The points chosen in the actor's Track Points"),
    ("LIMBS", "Limbs", "Every point of the chosen limbs"),
    ("POINTS", "Points", "The chosen points"),
]
TRACK_SEGMENT_ITEMS = [
    ("ALL", "All Segments", "Track between every pair of neighbouring keyframes"),
    ("CURRENT", "Current Segment",
     "Track again only between the keyframes around the current frame (both segments at a "
     "keyframe): after a correction there, every other segment keeps its tracks"),
]
PREFILL_ITEMS = [
    ("AUTO", "Tracks, Else Result",
     "Keep the tracked marker of a point where there is one, else place it at the "
     "reprojected result"),
    ("TRACKS", "Tracks", "Make the tracked markers at the frame keyed"),
    ("RESULT", "Result", "Place every point at the reprojected result"),
    ("NONE", "Nothing", "Annotate every point yourself"),
]


class VIDEOMOCAP_PG_solve(bpy.types.PropertyGroup):
    """What Track Joints follows, what the review overlay draws, how refinement starts."""

    track_mode: EnumProperty(name="Track", items=TRACK_MODE_ITEMS, default="ACTOR",
                             description="Which points Track Joints follows")
    track_limbs: EnumProperty(name="Limbs", items=LIMB_ITEMS, options={'ENUM_FLAG'},
                              default=set(names.LIMBS),
                              description="Limbs whose points Track Joints follows")
    track_points: EnumProperty(name="Points", items=POINT_ITEMS, options={'ENUM_FLAG'},
                               default=set(names.POINTS),
                               description="Points Track Joints follows")
    track_segments: EnumProperty(name="Segments", items=TRACK_SEGMENT_ITEMS, default="ALL",
                                 description="Where Track Joints tracks")
    all_actors: BoolProperty(name="All Actors", default=False,
                             description="Solve every actor of the clip (off: the active actor)")
    show_review: BoolProperty(name="Reprojected Skeleton", default=True,
                              description="Draw the solved skeleton, seen by the solved camera, "
                                          "over the footage in the Clip Editor")
    show_error_lines: BoolProperty(name="Error Lines", default=True,
                                   description="Draw a line from each 2D marker to its "
                                               "reprojected joint")
    show_labels: BoolProperty(name="Labels", default=False,
                              description="Write the joint names next to the reprojected joints")
    drag_radius_px: IntProperty(name="Pick Radius", default=24, min=4, soft_max=80, subtype='PIXEL',
                                description="Drag Joint picks the reprojected joint nearest the "
                                            "mouse within this distance")
    prefill: EnumProperty(name="Pre-fill", items=PREFILL_ITEMS, default="AUTO",
                          description="How Make Secondary Keyframe fills in the new keyframe's "
                                      "points")


classes = (VIDEOMOCAP_PG_solve,)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    """Register the property group and add ``Scene.videomocap_solve``."""
    _register_classes()
    bpy.types.Scene.videomocap_solve = PointerProperty(type=VIDEOMOCAP_PG_solve)


def unregister():
    """Remove ``Scene.videomocap_solve``, then the property group."""
    del bpy.types.Scene.videomocap_solve
    _unregister_classes()
