"""Scene and movie-clip properties: the user's annotation besides the 2D tracks.

``scene.videomocap`` (:class:`VIDEOMOCAP_PG_scene`) holds the camera mode and
the solver settings; ``clip.videomocap`` (:class:`VIDEOMOCAP_PG_clip`) holds
the clip's actors. An actor's ``name`` is the name of the clip's tracking
object whose tracks (named by the skeleton's points) are its 2D annotation.
Enum identifiers of points, bones, directions and contact kinds are the
capture format's own strings (``solvers/names.py``).
"""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from ..solvers import names

POINT_ITEMS = [(p, p, f"Skeleton point {p}") for p in names.POINTS]
BONE_ITEMS = [(b, b, f"Bone {b} ({f} to {t})") for b, (f, t) in names.BONE_ENDS.items()]
DIRECTION_ITEMS = [
    ("parent_closer", "Parent Closer", "The bone's first point is nearer the camera"),
    ("child_closer", "Child Closer", "The bone's second point is nearer the camera"),
    ("parallel", "Parallel", "The bone is parallel to the image plane"),
]
CONTACT_ITEMS = [
    ("ground", "Ground", "The foot sole under the point rests on the ground"),
    ("fixed", "Fixed", "The point is stationary at an unknown place (bar, chair, wall)"),
    ("distance", "Distance", "Two points keep a constant distance (hands on a barbell)"),
]
CAMERA_MODE_ITEMS = [
    ("STATIC_UNKNOWN_FOCAL", "Static, Unknown Focal",
     "Static camera, lens unknown: the solvers estimate the camera pose and assume a normal lens "
     "(about 40 mm full-frame); Known Focal is better when the lens is known"),
    ("STATIC_KNOWN", "Static, Known Focal",
     "Static camera with the clip's focal length (Track > Camera); "
     "the solvers estimate the camera pose"),
    ("STATIC_POSED", "Static, Known Pose",
     "Static camera: focal length and pose of the camera object"),
    ("MOVING", "Moving (Solved)",
     "Moving camera solved by Blender's tracker, or an animated camera object"),
]
OVERLAY_LABEL_ITEMS = [
    ("NONE", "None", "No point names"),
    ("SELECTED", "Selected", "Names of the selected points and of the point to place next"),
    ("ALL", "All", "Every point's name"),
]
assert [i[0] for i in DIRECTION_ITEMS] == list(names.BONE_DIRECTIONS)
assert [i[0] for i in CONTACT_ITEMS] == list(names.CONTACT_KINDS)


class VIDEOMOCAP_PG_bone_direction(bpy.types.PropertyGroup):
    """Which end of a bone is nearer the camera at one keyframe."""

    bone: EnumProperty(name="Bone", items=BONE_ITEMS)
    direction: EnumProperty(name="Direction", items=DIRECTION_ITEMS)


class VIDEOMOCAP_PG_keyframe(bpy.types.PropertyGroup):
    """A frame where the user annotated the pose, with its bone hints."""

    frame: IntProperty(name="Frame", description="Clip frame number", default=1, min=1)
    bone_directions: CollectionProperty(type=VIDEOMOCAP_PG_bone_direction)
    active_bone_direction_index: IntProperty(default=0)


class VIDEOMOCAP_PG_contact(bpy.types.PropertyGroup):
    """A contact over an inclusive range of clip frames."""

    kind: EnumProperty(name="Kind", items=CONTACT_ITEMS)
    point: EnumProperty(name="Point", items=POINT_ITEMS, default="toe.L")
    point_b: EnumProperty(name="Second Point", items=POINT_ITEMS, default="wrist.R",
                          description="The other point of a distance contact")
    start: IntProperty(name="Start", description="First clip frame", default=1, min=1)
    end: IntProperty(name="End", description="Last clip frame (inclusive)", default=1, min=1)
    is_proposed: BoolProperty(
        name="Proposed", default=False,
        description="Proposed by Propose Ground Contacts and not accepted yet: "
                    "left out of the capture until accepted")


class VIDEOMOCAP_PG_actor(bpy.types.PropertyGroup):
    """One person in the clip; ``name`` is the tracking object's name."""

    mass_kg: FloatProperty(name="Mass", description="Body mass in kilograms",
                           default=70.0, min=1.0, soft_max=200.0, unit='MASS')
    height_m: FloatProperty(name="Height", description="Standing height; 0 = unknown",
                            default=0.0, min=0.0, soft_max=2.5, unit='LENGTH')
    annotation_sigma_px: FloatProperty(
        name="Point Precision",
        description="How precisely the keyframe points were placed, in pixels (one standard "
                    "deviation). Larger values trust the points less and the solver's pose prior "
                    "more; 0 trusts them exactly",
        default=2.0, min=0.0, soft_max=10.0, precision=1, subtype='PIXEL')
    pose_prior: EnumProperty(
        name="Poses",
        description="Which poses the keyframe solve expects where the points leave the depth open",
        items=(('learnt', "Everyday and Athletic",
                "Walking, running, jumping, dance, sport: a pose prior learnt from recorded motion"),
               ('minimal', "Unusual",
                "Contortion, lying, acrobatics, unusual props: only the head, neck, spine and thigh "
                "twist are kept near rest")),
        default='learnt')
    heel_height_m: FloatProperty(
        name="Heel Height",
        description="Height of the ankle joint above the floor as the actor stands in the clip, "
                    "footwear included; 0 = estimate it (7.5 cm for a 1.75 m adult, scaled with the "
                    "height). Heels and platform soles raise it by most of their height. Ground "
                    "contacts place the feet by it, so on a camera level with the floor a wrong heel "
                    "puts the whole body nearer or farther",
        default=0.0, min=0.0, soft_max=0.25, max=0.4, precision=3, unit='LENGTH')
    ball_height_m: FloatProperty(
        name="Ball Height",
        description="Height of the toe point (the ball of the foot) above the floor when it rests "
                    "on it, footwear included; 0 = estimate it (2 cm for a 1.75 m adult, scaled with "
                    "the height)",
        default=0.0, min=0.0, soft_max=0.1, max=0.4, precision=3, unit='LENGTH')
    heel_lift_m: FloatProperty(
        name="Shoe Lift, Heel",
        description="How far the actor's shoes lift the heel above the bare foot (Shoes sets a "
                    "trainer's 3 cm); added to the solve's bare-foot estimate while Heel Height is 0 "
                    "(at the actor's height, or its solved size when the height is 0). Above 0 the "
                    "feet push off at the shoes' front",
        default=0.0, min=0.0, soft_max=0.1, max=0.2, precision=3, unit='LENGTH')
    ball_lift_m: FloatProperty(
        name="Shoe Lift, Ball",
        description="How far the actor's shoes lift the ball of the foot above the bare foot; added "
                    "to the solve's estimate while Ball Height is 0",
        default=0.0, min=0.0, soft_max=0.1, max=0.2, precision=3, unit='LENGTH')
    keyframes: CollectionProperty(type=VIDEOMOCAP_PG_keyframe)
    active_keyframe_index: IntProperty(default=0)
    contacts: CollectionProperty(type=VIDEOMOCAP_PG_contact)
    active_contact_index: IntProperty(default=0)
    track_points: EnumProperty(
        name="Track Points", items=POINT_ITEMS, options={'ENUM_FLAG'},
        default=set(names.POINTS),
        description="Points the 2D tracker follows between keyframes")
    color: FloatVectorProperty(
        name="Colour", subtype='COLOR', size=3, min=0.0, max=1.0, default=(1.0, 1.0, 1.0),
        description="Colour of the actor's points in the Clip Editor overlay")


class VIDEOMOCAP_PG_clip(bpy.types.PropertyGroup):
    """The actors annotated in a movie clip."""

    actors: CollectionProperty(type=VIDEOMOCAP_PG_actor)
    active_actor_index: IntProperty(default=0)
    lines_focal: StringProperty(
        name="Lines Measurement", default="",
        description="What Focal Length from Lines last measured from the clip's scene lines")
    lines_focal_poor: BoolProperty(
        name="Poorly Determined", default=False,
        description="The last measurement from the scene lines was uncertain by more than 5 %")
    lines_horizontal: BoolProperty(
        name="Horizontal Edges", default=True,
        description="Both directions' edges are horizontal in the scene (floor edges, a wall's base "
                    "and top, shelves): the lines then also measure the camera's tilt and roll. Off "
                    "for vertical edges (door frames, poles)")
    has_world_up: BoolProperty(
        name="World Up Measured", default=False,
        description="The camera's tilt and roll were measured from horizontal scene lines; the "
                    "capture gives them to the solver (a static camera of unknown pose)")
    world_up: FloatVectorProperty(
        name="World Up", size=3, default=(0.0, -1.0, 0.0),
        description="The world's up direction in camera axes (x right, y down, z forward), measured")
    world_up_sigma_deg: FloatProperty(
        name="World Up Uncertainty", default=0.0, min=0.0,
        description="One standard deviation of the measured world up, degrees")


def _is_camera(_self, obj):
    return obj.type == 'CAMERA'


class VIDEOMOCAP_PG_scene(bpy.types.PropertyGroup):
    """Camera knowledge and solver settings of the scene."""

    camera_mode: EnumProperty(name="Camera", items=CAMERA_MODE_ITEMS,
                              default="STATIC_UNKNOWN_FOCAL")
    camera_object: PointerProperty(
        name="Camera Object", type=bpy.types.Object, poll=_is_camera,
        description="Camera giving the pose (empty: the scene camera, or the camera "
                    "solve of the clip)")
    friction_mu: FloatProperty(name="Friction", description="Ground friction coefficient",
                               default=0.8, min=0.0, soft_max=2.0)
    use_physics: BoolProperty(name="Physics", default=True,
                              description="Interpolate keyframes with the physics solver "
                                          "(off: key poses only)")
    physics_mode: EnumProperty(
        name="Key Poses", default='AUTO',
        items=[('AUTO', "Refitted",
                "Each segment is first solved with its key poses as soft targets, each key pose "
                "then moved to where its two segments put it and held: no kinks at the keyframes "
                "(measured on walking: ground force error 6.9 % instead of 7.8 % of body weight, "
                "contact slide 0.1 instead of 2.1 mm on the demo jump), about 1.5 times the time of "
                "Held. An actor that never leaves the ground (a walk) also gets gently smoothed "
                "contact forces. Exact key poses (Point Precision 0) are held"),
               ('HELD', "Held", "The key poses are held exactly and the segments between them "
                "are solved apart, in parallel (fastest; the paper's method)"),
               ('REFINED', "Refitted, Smooth Forces",
                "Refitted, and the contact forces are kept from jumping between frames "
                "more firmly than Refitted does for a walk, and for jumps and runs too "
                "(measured on walking: 7.2 % of body weight error, as Refitted within noise); landings "
                "from a flight keep their impact; the fit to the images is a little looser")],
        description="How the physics treats the key poses")
    soft_contact_ends: BoolProperty(
        name="Soft Contact Ends", default=True,
        description="A foot handing the weight over may touch down or lift a frame off its "
                    "marked contact, and does not push while off the floor (marked contacts "
                    "tend to begin a frame early; measured on walking without smoothed forces: "
                    "ground force error 48 % instead of 64 % of body weight); with Held key poses a "
                    "heel marked down to a keyframe that has it lifted rolls up about the ball "
                    "before it; a foot pushing off into the air rolls up onto its toes over its "
                    "last 0.1 s. Off: every marked contact frame is held")
    adaptive_smoothing: BoolProperty(
        name="Auto Smoothing", default=True,
        description="Solve again with less smoothing a stretch whose motion stays well above "
                    "the tracking noise in the images, such as a fast stride between keyframes "
                    "far apart (measured on a recorded run: 3D error 8.0 -> 5.9 cm). Off: one "
                    "smoothing weight for the whole clip, as in the paper")
    show_overlay: BoolProperty(
        name="Skeleton Overlay", default=True,
        description="Draw the annotated skeleton over the frame in the Clip Editor")
    overlay_labels: EnumProperty(
        name="Labels", items=OVERLAY_LABEL_ITEMS, default='SELECTED',
        description="Which point names the overlay writes next to the points")
    overlay_all_actors: BoolProperty(
        name="All Actors", default=True,
        description="Draw every actor's skeleton (the inactive ones dimmed), not only the "
                    "active actor's")
    overlay_legend: BoolProperty(
        name="Legend", default=True,
        description="Explain the bone-direction colours in the corner of the overlay")


classes = (
    VIDEOMOCAP_PG_bone_direction,
    VIDEOMOCAP_PG_keyframe,
    VIDEOMOCAP_PG_contact,
    VIDEOMOCAP_PG_actor,
    VIDEOMOCAP_PG_clip,
    VIDEOMOCAP_PG_scene,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register():
    """Register the property groups and add ``Scene/MovieClip.videomocap``."""
    _register_classes()
    bpy.types.Scene.videomocap = PointerProperty(type=VIDEOMOCAP_PG_scene)
    bpy.types.MovieClip.videomocap = PointerProperty(type=VIDEOMOCAP_PG_clip)


def unregister():
    """Remove the pointers, then the property groups."""
    del bpy.types.MovieClip.videomocap
    del bpy.types.Scene.videomocap
    _unregister_classes()
