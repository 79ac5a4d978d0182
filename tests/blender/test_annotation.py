"""Annotation in the Clip Editor (issue 6), end to end on a generated clip: the
jump of ``solvers.scenes`` rendered as a textured body, seen by a static camera.

Every operator runs through ``bpy.ops`` as the UI calls it; undo runs headless
once the undo stack exists (``ed.undo_push``) and the operator is called with
undo=True. The guided placement's modal loop and the overlay's drawing need
events and a GPU: tests/real/annotate_ui.py runs them in the real Blender.
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

from videomocap.solvers import formats, names
from videomocap.videomocap_addon import annotation, camera_io, capture_io, contact_proposal

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
_load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_load)
h = _load.helper("annotation_scene")

ROOT = Path(__file__).resolve().parents[2]
MY_OPERATOR_MODULES = ("annotation_ops", "placement_ops", "keypoint_ops", "lens_ops")


@pytest.fixture
def clip(empty_scene, gen):
    return h.load_clip(gen)


@pytest.fixture
def actor_clip(clip):
    assert bpy.ops.videomocap.actor_add(name="athlete", mass_kg=70.0) == {'FINISHED'}
    return clip


def _operators():
    out = []
    for cls in bpy.types.Operator.__subclasses__():
        module = getattr(cls, "__module__", "")
        if module.rsplit(".", 1)[-1] in MY_OPERATOR_MODULES and cls.__name__.startswith(
                "VIDEOMOCAP_OT_"):
            out.append(cls)
    return out


# ---------------------------------------------------------------- contract

def test_every_operator_is_searchable_undoable_and_says_why_it_is_greyed(empty_scene):
    ops = _operators()
    assert len(ops) >= 14, [o.__name__ for o in ops]
    for cls in ops:
        assert cls.bl_label and cls.bl_description, cls.__name__
        assert {'REGISTER', 'UNDO'} <= set(cls.bl_options), cls.__name__
    # no clip at all: every one is greyed out with a reason
    for cls in ops:
        category, name = cls.bl_idname.split(".")
        op = getattr(getattr(bpy.ops, category), name)
        assert not op.poll(), cls.bl_idname
        with pytest.raises(RuntimeError, match="movie clip"):
            op()


def test_poll_messages_name_the_missing_piece(clip):
    with pytest.raises(RuntimeError, match="Add an actor first"):
        bpy.ops.videomocap.keyframe_toggle()
    with pytest.raises(RuntimeError, match="Add an actor first"):
        bpy.ops.videomocap.place_point(point="head")
    bpy.ops.videomocap.actor_add()
    with pytest.raises(RuntimeError, match="Clip Editor"):
        bpy.ops.videomocap.place_joints()  # not over a Clip Editor
    with bpy.context.temp_override(**h.clip_editor(clip)):
        assert bpy.ops.videomocap.place_joints.poll()


def test_shortcuts_are_in_the_clip_editor_keymap(addon):
    km = bpy.context.window_manager.keyconfigs.addon.keymaps["Clip Editor"]
    ours = {(i.idname, i.type, i.alt, getattr(i.properties, "direction", None))
            for i in km.keymap_items if i.idname.startswith("videomocap.")}
    assert ("videomocap.place_joints", 'J', False, None) in ours
    assert ("videomocap.keyframe_toggle", 'K', True, None) in ours
    for key, direction in (('ONE', "parent_closer"), ('TWO', "child_closer"),
                           ('THREE', "parallel"), ('ZERO', "NONE")):
        assert ("videomocap.bone_direction_set", key, True, direction) in ours


def test_overlay_geometry_follows_markers_and_hints(actor_clip, gen):
    """What the draw handler draws (its GPU calls run in tests/real/annotate_ui.py)."""
    from videomocap.videomocap_addon import overlay

    clip = actor_clip
    actor = clip.videomocap.actors[0]
    h.annotate_keyframe(clip, gen, 16, points=("hip.L", "knee.L", "ankle.L", "pelvis"),
                        occluded=("ankle.L",))
    bpy.ops.videomocap.bone_direction_set(bone="femur.L", direction="parallel")
    points, bones, key = overlay.skeleton_geometry(clip, actor, 16, lambda co: tuple(co))
    assert key is not None and key.frame == 16
    assert set(points) == {"hip.L", "knee.L", "pelvis"}  # the occluded ankle is not drawn
    assert points["knee.L"][:2] == pytest.approx(h.gt_marker(gen, 16, "knee.L"))
    assert points["knee.L"][2] is True  # keyed
    assert {(b, d) for b, _, _, d in bones} == {("femur.L", "parallel"), ("pelvis.L", None)}
    assert set(overlay.HINT_COLORS) == {*names.BONE_DIRECTIONS, None}
    # a frame that is not a keyframe draws its markers with no hint colours
    points, bones, key = overlay.skeleton_geometry(clip, actor, 17, lambda co: tuple(co))
    assert key is None and points == {} and bones == []


# ---------------------------------------------------------------- actors

def test_actors_add_rename_remove_several_per_clip(clip):
    assert bpy.ops.videomocap.actor_add(name="fencer left", mass_kg=68.0,
                                        height_m=1.78) == {'FINISHED'}
    assert bpy.ops.videomocap.actor_add(name="fencer right", mass_kg=81.0) == {'FINISHED'}
    actors = clip.videomocap.actors
    assert [(a.name, a.mass_kg, a.height_m) for a in actors] == \
        [("fencer left", 68.0, pytest.approx(1.78)), ("fencer right", 81.0, 0.0)]
    assert {o.name for o in clip.tracking.objects} == {"Camera", "fencer left", "fencer right"}
    assert clip.videomocap.active_actor_index == 1

    before = h.snapshot(clip)
    for bad, why in (("fencer left", "already has"), ("Camera", "already has"),
                     ("", "empty"), ("x" * 64, "longer than 63")):
        with pytest.raises(RuntimeError, match=why):
            bpy.ops.videomocap.actor_rename(name=bad)
    with pytest.raises(RuntimeError, match="mass"):
        bpy.ops.videomocap.actor_add(name="ghost", mass_kg=0.0)
    assert h.snapshot(clip) == before

    assert bpy.ops.videomocap.actor_rename(name="épée right") == {'FINISHED'}
    assert actors[1].name == "épée right"
    assert clip.tracking.objects.get("épée right") is not None
    assert clip.tracking.objects.get("fencer right") is None

    # remove keeps the tracking object unless asked
    clip.tracking.objects["épée right"].tracks.new(name="head", frame=1)
    assert bpy.ops.videomocap.actor_remove() == {'FINISHED'}
    assert [a.name for a in actors] == ["fencer left"]
    assert len(clip.tracking.objects["épée right"].tracks) == 1
    assert bpy.ops.videomocap.actor_remove(delete_tracking_object=True) == {'FINISHED'}
    assert len(actors) == 0 and clip.tracking.objects.get("fencer left") is None
    with pytest.raises(RuntimeError, match="Add an actor first"):
        bpy.ops.videomocap.actor_remove()


# ---------------------------------------------------------------- keyframes

def test_keyframes_mark_unmark_and_jump(actor_clip, gen):
    clip, scene = actor_clip, bpy.context.scene
    actor = clip.videomocap.actors[0]
    for f in (30, 1, 16):
        scene.frame_set(f)
        assert bpy.ops.videomocap.keyframe_toggle() == {'FINISHED'}
    assert [k.frame for k in actor.keyframes] == [1, 16, 30]
    assert bpy.ops.videomocap.keyframe_toggle(action='MARK') == {'CANCELLED'}  # already
    h.annotate_keyframe(clip, gen, 16, points=("knee.L", "ankle.L"))
    bpy.ops.videomocap.bone_direction_set(bone="femur.L", direction="child_closer")
    assert bpy.ops.videomocap.keyframe_toggle() == {'FINISHED'}  # unmark 16
    assert [k.frame for k in actor.keyframes] == [1, 30]
    assert h.marker_co(clip, "athlete", "knee.L", 16) is not None  # markers stay
    assert bpy.ops.videomocap.keyframe_toggle(frame=16, action='MARK') == {'FINISHED'}
    assert actor.keyframes[1].bone_directions.items() == []  # hints went with the unmark

    scene.frame_set(20)
    assert bpy.ops.videomocap.keyframe_jump(target='NEXT') == {'FINISHED'}
    assert scene.frame_current == 30 and actor.active_keyframe_index == 2
    assert bpy.ops.videomocap.keyframe_jump(target='PREVIOUS') == {'FINISHED'}
    assert scene.frame_current == 16
    assert bpy.ops.videomocap.keyframe_jump(target='INDEX', index=0) == {'FINISHED'}
    assert scene.frame_current == 1
    with pytest.raises(RuntimeError, match="no keyframe number 9"):
        bpy.ops.videomocap.keyframe_jump(target='INDEX', index=8)


def test_a_keyframe_outside_the_clip_is_refused_and_changes_nothing(actor_clip):
    clip, scene = actor_clip, bpy.context.scene
    scene.frame_set(5)
    bpy.ops.videomocap.keyframe_toggle()
    before = h.snapshot(clip)
    n = clip.frame_duration
    for frame in (n + 1, 500):
        with pytest.raises(RuntimeError, match=rf"keyframe {frame} is outside clip .*1\.\.{n}"):
            bpy.ops.videomocap.keyframe_toggle(frame=frame)
    scene.frame_set(n + 3)  # the scene runs past the clip's end
    with pytest.raises(RuntimeError, match="outside clip"):
        bpy.ops.videomocap.keyframe_toggle()
    with pytest.raises(RuntimeError, match="outside clip"):
        bpy.ops.videomocap.item_add(target="KEYFRAME")
    with pytest.raises(RuntimeError, match="outside clip"):
        bpy.ops.videomocap.place_point(point="head", location=(0.5, 0.5))
    assert h.snapshot(clip) == before


# ---------------------------------------------------------------- points

def test_place_point_keys_markers_and_occluded_points_are_disabled(actor_clip, gen):
    clip = actor_clip
    actor = clip.videomocap.actors[0]
    h.annotate_keyframe(clip, gen, 16, occluded=("wrist.R",))
    assert [k.frame for k in actor.keyframes] == [16]  # placing marked the keyframe
    obj = clip.tracking.objects["athlete"]
    assert {t.name for t in obj.tracks} == set(names.POINTS) - {"wrist.R"}  # no track to mute
    for p in names.POINTS:
        state = annotation.point_state(obj, p, 16)
        assert state == ("missing" if p == "wrist.R" else "placed"), p
    x, y, mute, keyed = h.marker_co(clip, "athlete", "knee.L", 16)
    assert (x, y) == pytest.approx(h.gt_marker(gen, 16, "knee.L"), abs=1e-6)
    assert keyed and not mute
    assert obj.tracks.active.name == "toe.R" and obj.tracks["toe.R"].select

    # at the next keyframe the wrist is placed, then marked occluded: a disabled marker
    h.annotate_keyframe(clip, gen, 30, points=("wrist.R",))
    h.annotate_keyframe(clip, gen, 30, points=("wrist.R",), occluded=("wrist.R",))
    assert annotation.point_state(obj, "wrist.R", 30) == "occluded"
    # re-placing a point moves its marker, no second marker
    bpy.ops.videomocap.place_point(point="knee.L", location=(0.25, 0.5), frame=16)
    assert len([m for m in obj.tracks["knee.L"].markers if m.frame == 16]) == 1
    assert h.marker_co(clip, "athlete", "knee.L", 16)[:2] == pytest.approx((0.25, 0.5))

    before = h.snapshot(clip)
    with pytest.raises(RuntimeError, match="outside the frame"):
        bpy.ops.videomocap.place_point(point="head", location=(1.2, 0.5))
    with pytest.raises(RuntimeError, match="unknown point 'kneecap'"):
        bpy.ops.videomocap.place_point(point="kneecap", location=(0.5, 0.5))
    with pytest.raises(RuntimeError, match="not a keyframe"):
        bpy.ops.videomocap.place_point(point="head", location=(0.5, 0.5), frame=40,
                                       mark_keyframe=False)
    assert h.snapshot(clip) == before


def test_place_joints_starts_at_the_first_missing_point(actor_clip, gen):
    """The modal's start (its loop needs events: tests/real/annotate_ui.py)."""
    clip = actor_clip
    h.annotate_keyframe(clip, gen, 16, points=names.POINTS[:3])
    obj = clip.tracking.objects["athlete"]
    first = next(p for p in names.POINTS if annotation.point_state(obj, p, 16) == "missing")
    assert first == names.POINTS[3]


# ---------------------------------------------------------------- bone directions

def test_bone_direction_hints_from_panel_and_selection(actor_clip, gen):
    clip, scene = actor_clip, bpy.context.scene
    actor = clip.videomocap.actors[0]
    h.annotate_keyframe(clip, gen, 16)
    key = actor.keyframes[0]
    # the panel names the bone and the keyframe
    assert bpy.ops.videomocap.bone_direction_set(bone="femur.L", direction="parent_closer",
                                                 frame=16) == {'FINISHED'}
    # the shortcut: the bone ending at the active track
    obj = clip.tracking.objects["athlete"]
    obj.tracks.active = obj.tracks["elbow.R"]
    for t in obj.tracks:
        t.select = t.name == "elbow.R"
    assert bpy.ops.videomocap.bone_direction_set(direction="child_closer") == {'FINISHED'}
    # both ends selected designate the bone between them
    for t in obj.tracks:
        t.select = t.name in ("knee.R", "ankle.R")
    assert bpy.ops.videomocap.bone_direction_set(direction="parallel") == {'FINISHED'}
    hints = {hh.bone: hh.direction for hh in key.bone_directions}
    assert hints == {"femur.L": "parent_closer", "humerus.R": "child_closer",
                     "tibia.R": "parallel"}
    # the pelvis point is the hips' midpoint: its two bones must agree
    bpy.ops.videomocap.bone_direction_set(bone="pelvis.L", direction="parent_closer")
    bpy.ops.videomocap.bone_direction_set(bone="pelvis.R", direction="parent_closer")
    assert annotation.bone_direction(key, "pelvis.L") == "child_closer"
    assert bpy.ops.videomocap.bone_direction_set(bone="femur.L", direction="NONE") == \
        {'FINISHED'}
    assert annotation.bone_direction(key, "femur.L") is None

    before = h.snapshot(clip)
    obj.tracks.active = obj.tracks["pelvis"]
    for t in obj.tracks:
        t.select = t.name == "pelvis"
    with pytest.raises(RuntimeError, match="root"):
        bpy.ops.videomocap.bone_direction_set(direction="parallel")
    with pytest.raises(RuntimeError, match="unknown bone 'shin.L'"):
        bpy.ops.videomocap.bone_direction_set(bone="shin.L")
    scene.frame_set(17)
    with pytest.raises(RuntimeError, match="frame 17 is not a keyframe"):
        bpy.ops.videomocap.bone_direction_set(bone="back")
    assert h.snapshot(clip) == before


# ---------------------------------------------------------------- contacts

def test_contacts_editor_refuses_bad_contacts(actor_clip):
    clip = actor_clip
    actor = clip.videomocap.actors[0]
    assert bpy.ops.videomocap.contact_add(kind="ground", point="toe.L", start=1,
                                          end=20) == {'FINISHED'}
    assert bpy.ops.videomocap.contact_add(kind="distance", point="wrist.L", point_b="wrist.R",
                                          start=5, end=40) == {'FINISHED'}
    assert bpy.ops.videomocap.contact_add(kind="fixed", point="wrist.R", start=30,
                                          end=35) == {'FINISHED'}
    assert [(c.kind, c.point, c.start, c.end) for c in actor.contacts] == [
        ("ground", "toe.L", 1, 20), ("distance", "wrist.L", 5, 40), ("fixed", "wrist.R", 30, 35)]
    assert actor.contacts[1].point_b == "wrist.R"
    before = h.snapshot(clip)
    n = clip.frame_duration
    bad = [
        (dict(kind="ground", point="heel.L", start=1, end=5), "unknown contact point 'heel.L'"),
        (dict(kind="distance", point="wrist.L", point_b="hand.R", start=1, end=5),
         "unknown second contact point 'hand.R'"),
        (dict(kind="ground", point="wrist.L", start=1, end=5), "foot sole"),
        (dict(kind="distance", point="wrist.L", point_b="wrist.L", start=1, end=5),
         "two different points"),
        (dict(kind="fixed", point="wrist.L", start=10, end=4), "before its start"),
        (dict(kind="fixed", point="wrist.L", start=1, end=n + 1), "outside clip"),
    ]
    for props, message in bad:
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.videomocap.contact_add(**props)
    assert h.snapshot(clip) == before


def _import_without_contacts(clip, gen):
    doc = json.loads(json.dumps(gen.capture))
    for a in doc["actors"]:
        a["contacts"] = []
    capture_io.import_capture(bpy.context.scene, clip, doc)
    return clip.videomocap.actors[0]


def _inside_truth(gen, contact, margin=5):
    """Whether a proposed contact lies inside a true one, widened by
    ``margin`` frames each side: a proposal starts and ends at keyframes
    (15 frames apart here), the foot lands and lifts in between."""
    point, start, end = contact
    truth = gen.ground_truth.ground_contacts[point].copy()
    for _ in range(margin):
        truth[1:] |= truth[:-1].copy()
        truth[:-1] |= truth[1:].copy()
    frames = np.arange(start, end + 1) - gen.motion.frame_start
    return bool(np.all(truth[frames]))


def test_propose_ground_contacts_from_the_annotated_keyframes(clip, gen):
    actor = _import_without_contacts(clip, gen)
    keys = [k.frame for k in actor.keyframes]
    assert bpy.ops.videomocap.contacts_propose() == {'FINISHED'}
    proposed = [(c.point, c.start, c.end) for c in actor.contacts]
    assert all(c.is_proposed and c.kind == "ground" for c in actor.contacts)
    print("keyframes", keys, "proposed", proposed)
    # every proposal is a true contact, and each foot point's stance phases are found
    assert proposed and all(_inside_truth(gen, c) for c in proposed), proposed
    for p in names.FOOT_CONTACT_POINTS:
        assert any(c[0] == p and c[1] == keys[0] for c in proposed), (p, proposed)
        assert any(c[0] == p and c[2] == keys[-1] for c in proposed), (p, proposed)
    # not accepted yet: left out of the capture, with a warning
    doc, log = capture_io.export_capture(bpy.context.scene, clip)
    assert doc["actors"][0]["contacts"] == []
    assert any("proposed contact" in m for _, m in log)
    # a second run proposes nothing new
    assert bpy.ops.videomocap.contacts_propose() == {'CANCELLED'}
    # accept one, reject the rest
    actor.active_contact_index = 0
    assert bpy.ops.videomocap.contacts_accept(only_active=True) == {'FINISHED'}
    assert bpy.ops.videomocap.contacts_reject() == {'FINISHED'}
    assert [(c.point, c.start, c.end, c.is_proposed) for c in actor.contacts] == \
        [(*proposed[0], False)]
    doc, _ = capture_io.export_capture(bpy.context.scene, clip)
    p, s, e = proposed[0]
    assert doc["actors"][0]["contacts"] == [{"kind": "ground", "point": p, "start": s, "end": e}]
    with pytest.raises(RuntimeError, match="No proposed contact"):
        bpy.ops.videomocap.contacts_accept()


def test_tracked_markers_between_keyframes_veto_a_foot_that_left_the_ground(clip, gen):
    """With keyframes only, a toe near the same spot before and after the jump
    looks still across the flight (this seed); the tracked markers between the
    keyframes show it left."""
    from videomocap.solvers.scenes.capture_builder import make_capture

    doc, _ = make_capture(gen.motion, gen.camera, noise_px=1.0, seed=7, extrinsics="none",
                          known_focal=False, track_noise_px=0.5)
    for a in doc["actors"]:
        a["contacts"] = []
    keyed = json.loads(json.dumps(doc))
    for a in keyed["actors"]:
        a["observations"] = [o for o in a["observations"] if o["source"] == "key"]
    scene = bpy.context.scene
    capture_io.import_capture(scene, clip, keyed)
    bpy.ops.videomocap.contacts_propose()
    actor = clip.videomocap.actors[0]
    keys_only = [(c.point, c.start, c.end) for c in actor.contacts]
    assert ("toe.R", 1, 74) in keys_only  # the flight bridged
    bpy.ops.videomocap.contacts_reject()
    capture_io.import_capture(scene, clip, doc)  # now with the tracked markers
    bpy.ops.videomocap.contacts_propose()
    tracked = [(c.point, c.start, c.end) for c in actor.contacts]
    print("keyframes only:", keys_only, "with tracks:", tracked)
    assert len(tracked) == 8 and all(_inside_truth(gen, c) for c in tracked), tracked


def test_propose_refuses_a_moving_camera_without_key_poses(clip, gen):
    _import_without_contacts(clip, gen)
    bpy.context.scene.videomocap.camera_mode = "MOVING"
    before = h.snapshot(clip)
    with pytest.raises(RuntimeError, match="camera moves"):
        bpy.ops.videomocap.contacts_propose()
    with pytest.raises(RuntimeError, match="No imported result"):
        bpy.ops.videomocap.contacts_propose(source='RESULT')
    assert h.snapshot(clip) == before


def _posed_armature(actor_name, points):
    """An armature tagged as ``actor_name``'s imported result, its bones
    between the given world points (one pose)."""
    from videomocap.videomocap_addon.armature_io import ROLE_ARMATURE, TAG_ACTOR, TAG_ROLE

    data = bpy.data.armatures.new("result")
    obj = bpy.data.objects.new("result", data)
    bpy.context.scene.collection.objects.link(obj)
    obj[TAG_ACTOR], obj[TAG_ROLE] = actor_name, ROLE_ARMATURE
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    for bone, (a, b) in names.BONE_ENDS.items():
        eb = data.edit_bones.new(bone)
        eb.head = points[names.POINT_INDEX[a]]
        eb.tail = points[names.POINT_INDEX[b]]
    bpy.ops.object.mode_set(mode='OBJECT')
    return obj


def test_propose_from_the_solved_key_poses(clip, gen):
    """With a result armature of the actor (here standing still in the first
    frame's pose, feet on the ground), the proposal uses its 3D points, even
    with a moving camera."""
    actor = _import_without_contacts(clip, gen)
    bpy.context.scene.videomocap.camera_mode = "MOVING"
    _posed_armature(actor.name, gen.ground_truth.points[0])
    keys = [k.frame for k in actor.keyframes]
    assert bpy.ops.videomocap.contacts_propose(source='RESULT') == {'FINISHED'}
    assert sorted((c.point, c.start, c.end) for c in actor.contacts) == \
        sorted((p, keys[0], keys[-1]) for p in names.FOOT_CONTACT_POINTS)


def test_proposal_numbers_against_the_ground_truth(gen):
    """The bpy-free core on the exact 3D and 2D truth of every keyframe."""
    truth = gen.ground_truth
    keys = np.array(truth.keyframes)
    idx = keys - gen.motion.frame_start
    world = contact_proposal.propose_from_world(keys, truth.points[idx], truth.height_m)
    image = contact_proposal.propose_from_image(keys, truth.uv[idx],
                                                np.ones((len(keys), 18), bool))
    for found in (world, image):
        assert found and all(_inside_truth(gen, c) for c in found), found
    assert {c[0] for c in world} == set(names.FOOT_CONTACT_POINTS)


# ---------------------------------------------------------------- camera

def test_camera_warnings(actor_clip):
    clip, scene = actor_clip, bpy.context.scene
    settings = scene.videomocap
    actor = clip.videomocap.actors[0]
    warnings = camera_io.camera_warnings(scene, clip, settings)
    text = " | ".join(m for _, m in warnings)
    assert "floor not set" in text and "focal length not estimable" in text, text
    actor.height_m = 1.75  # a height relates image size to distance
    assert "not estimable" not in " ".join(m for _, m in
                                           camera_io.camera_warnings(scene, clip, settings))
    bpy.ops.videomocap.contact_add(kind="ground", point="toe.L", start=1, end=5)
    assert camera_io.camera_warnings(scene, clip, settings) == []

    settings.camera_mode = "MOVING"
    warnings = camera_io.camera_warnings(scene, clip, settings)
    assert warnings and warnings[0][0] == "ERROR" and "camera not solved" in warnings[0][1]
    cam = bpy.data.objects.new("Tracked", bpy.data.cameras.new("Tracked"))
    scene.collection.objects.link(cam)
    cam.constraints.new('CAMERA_SOLVER').use_active_clip = True
    warnings = camera_io.camera_warnings(scene, clip, settings)
    assert warnings[0][0] == "ERROR" and "has none" in warnings[0][1], warnings
    # the floor is "set" once Set Floor / Origin moved the camera (or its parent)
    assert not camera_io.floor_is_set(scene, clip, cam)
    cam.location.z = 1.6
    assert camera_io.floor_is_set(scene, clip, cam)

    settings.camera_mode = "STATIC_POSED"
    settings.camera_object = None
    scene.camera = None
    assert camera_io.camera_warnings(scene, clip, settings)[0][0] == "ERROR"


# ---------------------------------------------------------------- undo

def _undo_redo(step, check_after):
    """Run ``step()`` (an operator with undo=True), undo, redo; the state
    before and after is compared through the snapshot."""
    clip_name = bpy.context.scene.active_clip.name
    before = h.snapshot(bpy.data.movieclips[clip_name])
    assert step() == {'FINISHED'}
    after = h.snapshot(bpy.data.movieclips[clip_name])
    assert after != before
    check_after(bpy.data.movieclips[clip_name])
    assert bpy.ops.ed.undo() == {'FINISHED'}
    assert h.snapshot(bpy.data.movieclips[clip_name]) == before  # data re-read: fetch again
    assert bpy.ops.ed.redo() == {'FINISHED'}
    assert h.snapshot(bpy.data.movieclips[clip_name]) == after


def test_every_annotation_operator_undoes_and_redoes(clip, gen, tmp_path):
    """Undo restores data-blocks by re-reading them: every Python reference
    (scene, clip, actor) is fetched again after each undo."""
    h.start_undo()
    ops = bpy.ops.videomocap
    U = ('EXEC_DEFAULT', True)

    def actors(c):
        return [a.name for a in c.videomocap.actors]

    _undo_redo(lambda: ops.actor_add(*U, name="athlete", mass_kg=80.0),
               lambda c: actors(c) == ["athlete"] or pytest.fail(actors(c)))
    _undo_redo(lambda: ops.actor_rename(*U, name="jumper"),
               lambda c: c.tracking.objects.get("jumper") or pytest.fail("not renamed"))
    _undo_redo(lambda: ops.actor_footwear(*U, footwear='SHOES'),
               lambda c: c.videomocap.actors[0].heel_lift_m > 0 or pytest.fail("no shoe lift"))
    bpy.context.scene.frame_set(16)
    _undo_redo(lambda: ops.keyframe_toggle(*U), lambda c: None)
    _undo_redo(lambda: ops.place_point(*U, point="knee.L", location=h.gt_marker(gen, 16,
                                                                               "knee.L")),
               lambda c: None)
    _undo_redo(lambda: ops.place_point(*U, point="knee.L", occluded=True), lambda c: None)
    _undo_redo(lambda: ops.bone_direction_set(*U, bone="femur.L", direction="parallel"),
               lambda c: None)
    _undo_redo(lambda: ops.item_add(*U, target="CONTACT"), lambda c: None)
    _undo_redo(lambda: ops.contact_add(*U, kind="fixed", point="wrist.L", start=3, end=9),
               lambda c: None)
    _undo_redo(lambda: ops.item_remove(*U, target="CONTACT"), lambda c: None)
    bpy.context.scene.frame_set(30)
    bpy.ops.videomocap.keyframe_toggle(*U)
    _undo_redo(lambda: ops.keyframe_jump(*U, target='PREVIOUS'), lambda c: None)
    # the 2D annotation the proposal needs, then propose / accept / reject
    for f in (16, 30):
        h.annotate_keyframe(bpy.data.movieclips[0], gen, f)
    bpy.ops.ed.undo_push(message="annotated")
    _undo_redo(lambda: ops.contacts_propose(*U), lambda c: None)
    _undo_redo(lambda: ops.contacts_accept(*U), lambda c: None)
    bpy.ops.ed.undo()  # back to proposals not accepted
    _undo_redo(lambda: ops.contacts_reject(*U), lambda c: None)
    coco = tmp_path / "one.json"
    coco.write_text(json.dumps({"keypoints": [v for xy in gen.ground_truth.uv[40, :17]
                                              for v in (*(xy - 0.5), 2)]}))
    bpy.context.scene.frame_set(41)
    _undo_redo(lambda: ops.import_keypoints(*U, filepath=str(coco)), lambda c: None)
    _undo_redo(lambda: ops.actor_remove(*U, delete_tracking_object=True),
               lambda c: actors(c) == [] or pytest.fail(actors(c)))


# ---------------------------------------------------------------- storage and export

def _full_annotation(clip, gen):
    scene = bpy.context.scene
    bpy.ops.videomocap.actor_add(name="athlete", mass_kg=72.5, height_m=1.75)
    actor = clip.videomocap.actors[0]
    actor.color = (0.2, 0.9, 0.3)
    actor.track_points = set(names.POINTS) - {"head"}
    for f in (1, 30, 74):
        h.annotate_keyframe(clip, gen, f, occluded=("wrist.R",) if f == 30 else ())
    scene.frame_set(30)
    bpy.ops.videomocap.bone_direction_set(bone="femur.L", direction="child_closer")
    bpy.ops.videomocap.bone_direction_set(bone="pelvis.L", direction="parallel")
    bpy.ops.videomocap.contact_add(kind="distance", point="wrist.L", point_b="wrist.R",
                                   start=2, end=20)
    bpy.ops.videomocap.contacts_propose()
    bpy.ops.videomocap.contacts_accept()
    bpy.ops.videomocap.contacts_propose()  # nothing new: all kept as they are
    actor.contacts[-1].is_proposed = True  # one proposal left pending
    bpy.ops.videomocap.actor_add(name="coach", mass_kg=90.0)
    for f in (5, 60):
        h.annotate_keyframe(clip, gen, f, points=("head", "pelvis"))
    settings = scene.videomocap
    settings.overlay_labels, settings.overlay_all_actors = 'ALL', False
    return actor


def test_save_and_reload_keep_every_annotation(clip, gen, tmp_path):
    _full_annotation(clip, gen)
    before = h.snapshot(clip)
    assert before["objects"]["athlete"]["wrist.R"][1][3] is True  # the occluded marker
    path = str(tmp_path / "annotated.blend")
    assert bpy.ops.wm.save_as_mainfile(filepath=path) == {'FINISHED'}
    assert bpy.ops.wm.read_homefile(use_empty=True) == {'FINISHED'}
    assert len(bpy.data.movieclips) == 0
    assert bpy.ops.wm.open_mainfile(filepath=path) == {'FINISHED'}
    clip = bpy.data.movieclips[0]
    assert h.snapshot(clip) == before


def test_export_covers_every_annotation_and_the_solvers_read_it(clip, gen, tmp_path):
    actor = _full_annotation(clip, gen)
    out = tmp_path / "capture.json"
    assert bpy.ops.videomocap.export_capture(filepath=str(out)) == {'FINISHED'}
    doc = json.loads(out.read_text())
    formats.parse_capture(doc, str(tmp_path))
    athlete, coach = doc["actors"]
    assert (athlete["name"], athlete["mass_kg"], athlete["height_m"]) == ("athlete", 72.5, 1.75)
    assert athlete["annotation_sigma_px"] == 2.0  # the default: points clicked by hand
    assert athlete["pose_prior"] == "learnt"  # the default: everyday and athletic motion
    assert "sole_heights_m" not in athlete  # the default: the solvers estimate the soles
    assert athlete["keyframes"] == [1, 30, 74] and coach["keyframes"] == [5, 60]
    assert athlete["bone_directions"] == {"30": {"femur.L": "child_closer",
                                                 "pelvis.L": "parallel"}}
    obs = {(o["point"], o["frame"]): o for o in athlete["observations"]}
    assert len(obs) == 3 * 18 - 1 and ("wrist.R", 30) not in obs  # occluded: unobserved
    assert all(o["source"] == "key" for o in obs.values())
    np.testing.assert_allclose(obs[("knee.L", 30)]["uv"],
                               h.true_uv(gen, 30)[names.POINT_INDEX["knee.L"]], atol=1e-3)
    accepted = [c for c in actor.contacts if not c.is_proposed]
    assert len(athlete["contacts"]) == len(accepted) and len(accepted) < len(actor.contacts)
    assert {"kind": "distance", "points": ["wrist.L", "wrist.R"], "start": 2,
            "end": 20} in athlete["contacts"]
    assert athlete["track_points"] == [p for p in names.POINTS if p != "head"]
    assert doc["camera"]["focal_px"] is None and not doc["camera"].get("extrinsics")

    # python -m solvers reads it (the keyframe stage, on the one complete actor)
    del doc["actors"][1]
    single = tmp_path / "single.json"
    single.write_text(json.dumps(doc))
    run = subprocess.run([sys.executable, "-m", "solvers", "reconstruct", str(single), "-o",
                          str(tmp_path / "result.json"), "--stage", "keyframes"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((tmp_path / "result.json").read_text())
    solved = result["actors"][0]
    print("keyframe solve:", solved["diagnostics"]["status"],
          f"{solved['diagnostics']['reprojection_px_mean']:.2f} px")
    assert solved["frames"][0] == 1 and solved["frames"][-1] == 74
    assert solved["diagnostics"]["reprojection_px_mean"] < 3.0


def test_footwear_sets_the_soles_and_the_capture_says_so(clip):
    """Shoes: Heel and Ball Height back to auto and the solvers' trainer's lift, which
    the capture carries as footwear_lift_m (the solve adds it to its estimate at the
    actor's solved size); a measured Heel Height keeps the heel out of the lift;
    Bare Feet: all 0, nothing written; an unknown footwear is refused."""
    from videomocap.solvers.skeleton import SHOE_LIFT_M
    ann = annotation
    bpy.ops.videomocap.actor_add(name="runner", mass_kg=70.0, height_m=1.86)
    actor = clip.videomocap.actors[0]
    actor.heel_height_m = 0.11
    assert bpy.ops.videomocap.actor_footwear(footwear='SHOES') == {'FINISHED'}
    assert (actor.heel_height_m, actor.ball_height_m) == (0.0, 0.0)
    assert (actor.heel_lift_m, actor.ball_lift_m) == pytest.approx((SHOE_LIFT_M["ankle"], SHOE_LIFT_M["toe"]))

    for frame in (1, 10):
        key = actor.keyframes.add()
        key.frame = frame

    def exported():
        return capture_io.export_capture(bpy.context.scene, clip)[0]["actors"][0]

    doc = exported()
    assert doc["footwear_lift_m"] == pytest.approx(SHOE_LIFT_M) and "sole_heights_m" not in doc
    actor.heel_height_m = 0.12        # measured: the shoe is in it
    doc = exported()
    assert doc["sole_heights_m"] == pytest.approx({"ankle": 0.12})
    assert doc["footwear_lift_m"] == pytest.approx({"toe": SHOE_LIFT_M["toe"]})
    assert bpy.ops.videomocap.actor_footwear(footwear='BARE') == {'FINISHED'}
    assert (actor.heel_height_m, actor.ball_height_m, actor.heel_lift_m, actor.ball_lift_m) == (0, 0, 0, 0)
    doc = exported()
    assert "footwear_lift_m" not in doc and "sole_heights_m" not in doc
    with pytest.raises(ann.AnnotationError, match="unknown footwear"):
        ann.footwear_soles("SANDALS")


def test_propose_from_key_poses_on_platform_soles_uses_the_actor_soles(clip, gen):
    """Key poses of an actor on 6 cm platforms stand the feet 6 cm above the bare-foot
    default, beyond the proposal's 4 cm: nothing is proposed until the actor's Heel and
    Ball Height say so (or Shoes and a Shoe Lift that large)."""
    actor = _import_without_contacts(clip, gen)
    P = gen.ground_truth.points[0].copy()
    P[:, 2] += 0.06
    _posed_armature(actor.name, P)
    assert bpy.ops.videomocap.contacts_propose(source='RESULT') == {'CANCELLED'}   # none found
    assert not [c for c in actor.contacts if c.kind == "ground"]
    truth = gen.motion.sole_heights
    actor.heel_height_m, actor.ball_height_m = truth["ankle"] + 0.06, truth["toe"] + 0.06
    assert bpy.ops.videomocap.contacts_propose(source='RESULT') == {'FINISHED'}
    keys = [k.frame for k in actor.keyframes]
    assert sorted((c.point, c.start, c.end) for c in actor.contacts) == \
        sorted((p, keys[0], keys[-1]) for p in names.FOOT_CONTACT_POINTS)
    assert annotation.actor_soles(actor) == pytest.approx({"ankle": truth["ankle"] + 0.06,
                                                           "toe": truth["toe"] + 0.06})
    actor.heel_height_m = actor.ball_height_m = 0.0
    actor.heel_lift_m = actor.ball_lift_m = 0.05
    bare = annotation.default_sole_heights(actor.height_m) if actor.height_m > 0 else annotation.default_sole_heights()
    assert annotation.actor_soles(actor) == pytest.approx({"ankle": bare["ankle"] + 0.05, "toe": bare["toe"] + 0.05})
