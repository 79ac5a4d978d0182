"""Solve, review and refine in Blender (bpy module): the job runner runs the real
``python -m solvers`` in a subprocess; cancelling and failing leave the scene as it was
and keep the previous result; Drag Joint and Make Secondary Keyframe keep the marker
bookkeeping the capture export relies on; segment re-solves merge into the result.

The scene: the procedural jump of ``solvers.scenes`` seen by a known static camera,
annotated at its keyframes with tracked markers in between, imported into a clip of a
generated (black) video of the same size.
"""

import copy
import json
import os
import signal
import sys
import time

import bpy
import cv2
import numpy as np
import pytest

from videomocap.solvers import formats, names, stages
from videomocap.solvers.scenes import scene as scenes
from videomocap.videomocap_addon import (annotation, capture_io, jobs, overlay_review, refine,
                                         solve_apply)
from videomocap.videomocap_addon import conversions as conv
from videomocap.videomocap_addon.operators import solve_ops

ACTOR = "athlete"


class Reports:
    """Collects what an operator-like caller reports (for finish_job outside an operator)."""

    def __init__(self):
        self.lines = []

    def report(self, level, text):
        self.lines.append((next(iter(level)), text))

    def levels(self):
        return [lv for lv, _ in self.lines]


@pytest.fixture(scope="module")
def jump():
    """The generated capture (known static camera) and its ground truth."""
    return scenes.make_scene("jump", "static_known", render=False, track_noise_px=0.5, seed=1)


def load_clip(scene, tmp_path, scene_data):
    """A clip of a black video the size of ``scene_data``'s capture, annotated with it."""
    capture = scene_data.capture
    video = capture["video"]
    path = str(tmp_path / "jump.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), video["fps"],
                             (video["width"], video["height"]))
    frame = np.zeros((video["height"], video["width"], 3), np.uint8)
    for _ in range(video["frame_end"]):
        writer.write(frame)
    writer.release()
    clip = bpy.data.movieclips.load(path)
    clip.tracking.camera.sensor_width = 36.0
    scene.active_clip = clip
    doc = copy.deepcopy(capture)
    doc["video"]["path"] = path
    capture_io.import_capture(scene, clip, doc)
    scene.frame_start, scene.frame_end = 1, video["frame_end"]
    return clip


@pytest.fixture
def clip(addon, empty_scene, tmp_path, jump):
    return load_clip(empty_scene, tmp_path, jump)


def snapshot(scene):
    """Everything a solve may change: objects, actions, markers, actor settings, frames."""
    out = {"objects": sorted((o.name, o.type, o.as_pointer()) for o in bpy.data.objects),
           "actions": sorted(a.name for a in bpy.data.actions),
           "collections": sorted(c.name for c in bpy.data.collections),
           "frames": (scene.frame_current, scene.frame_start, scene.frame_end)}
    markers = []
    for clip in bpy.data.movieclips:
        for obj in clip.tracking.objects:
            for t in obj.tracks:
                for m in t.markers:
                    markers.append((clip.name, obj.name, t.name, m.frame, round(m.co[0], 7),
                                    round(m.co[1], 7), m.mute, m.is_keyed))
        for a in clip.videomocap.actors:
            out[f"actor {a.name}"] = ([k.frame for k in a.keyframes],
                                      [(c.kind, c.point, c.start, c.end) for c in a.contacts],
                                      sorted(a.track_points))
    out["markers"] = sorted(markers)
    for o in bpy.data.objects:
        if o.get("videomocap_actor"):
            out[f"result {o.name}"] = (o.get(solve_apply.REVISION_PROP),
                                       o.animation_data.action.name if o.animation_data else None)
    return out


def _export(scene, clip):
    doc, _ = capture_io.export_capture(scene, clip)
    return doc


def _observation(doc, point, frame):
    actor = next(a for a in doc["actors"] if a["name"] == ACTOR)
    return next((o for o in actor["observations"] if o["point"] == point and o["frame"] == frame),
                None)


def _solve_key_poses():
    assert bpy.ops.videomocap.solve_key_poses() == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    assert arm is not None
    return arm


# ---------------------------------------------------------------- the runner itself

def test_solver_environment_mirrors_blender_paths(tmp_path):
    root = jobs.extension_root()
    assert os.path.isdir(os.path.join(root, "solvers"))
    assert jobs.python_executable() == sys.executable
    env = jobs.solver_environment(root, paths=[str(tmp_path), str(tmp_path / "missing"), ""],
                                  base={"PYTHONHOME": "/elsewhere", "PATH": "/bin"})
    assert env["PYTHONPATH"].split(os.pathsep) == [root, str(tmp_path)]
    assert "PYTHONHOME" not in env and env["PYTHONNOUSERSITE"] == "1" and env["PATH"] == "/bin"
    full = jobs.solver_environment()["PYTHONPATH"].split(os.pathsep)
    expected = [root]
    for p in sys.path:
        if p and os.path.isdir(p) and os.path.abspath(p) not in expected:
            expected.append(os.path.abspath(p))
    assert full == expected


def test_parse_line():
    assert jobs.parse_line("PROGRESS 0.420 keyframes: depth signs\n") == \
        ("PROGRESS", pytest.approx(0.42), "keyframes: depth signs")
    assert jobs.parse_line("PROGRESS 1.7 x") == ("PROGRESS", 1.0, "x")
    assert jobs.parse_line("WARNING athlete: focal length unobservable") == \
        ("WARNING", None, "athlete: focal length unobservable")
    assert jobs.parse_line("ERROR stage 'track' is not built yet") == \
        ("ERROR", None, "stage 'track' is not built yet")
    assert jobs.parse_line("Traceback (most recent call last):") == \
        ("OTHER", None, "Traceback (most recent call last):")
    assert jobs.parse_line("PROGRESS half done")[0] == "OTHER"


def test_check_job_runs_the_real_cli(clip, tmp_path):
    path = str(tmp_path / "capture.json")
    capture_io.write_capture(_export(bpy.context.scene, clip), path)
    job = jobs.SolverJob([jobs.Step("Check", ["check", path])], str(tmp_path / "work"),
                         title="Check", keep=True)
    assert jobs.run_blocking(job, timeout=60) == jobs.SUCCEEDED
    assert job.returncode == 0 and job.fraction == 1.0
    assert "valid capture, 640x360 frames 1..74" in job.outcomes[0].summary
    assert job.report_lines()[-1][0] == "INFO"


def test_two_steps_and_a_missing_output_fail_clearly(clip, tmp_path):
    path = str(tmp_path / "capture.json")
    capture_io.write_capture(_export(bpy.context.scene, clip), path)
    job = jobs.SolverJob([jobs.Step("Check", ["check", path], weight=1.0),
                          jobs.Step("Check again", ["check", path], str(tmp_path / "never.json"))],
                         str(tmp_path / "work"), title="Two")
    assert jobs.run_blocking(job, timeout=60) == jobs.FAILED
    assert [o.label for o in job.outcomes] == ["Check", "Check again"]
    assert "Check again failed: the solver reported success but wrote no never.json" in job.error


# ---------------------------------------------------------------- solving from the operators

def test_key_poses_imports_the_result_and_its_review(clip, jump):
    scene = bpy.context.scene
    before = snapshot(scene)
    if not stages.is_built("keyframes"):
        with pytest.raises(RuntimeError, match="not built yet"):
            bpy.ops.videomocap.solve_key_poses()
        assert snapshot(scene) == before
        pytest.skip("the keyframe stage is not built yet")
    arm = _solve_key_poses()
    keyframes = jump.capture["actors"][0]["keyframes"]
    rev = solve_apply.review(arm)
    assert rev.frames.tolist() == keyframes
    # annotations untouched by solving
    after = snapshot(scene)
    assert after["markers"] == before["markers"] and after[f"actor {ACTOR}"] == before[f"actor {ACTOR}"]
    # review figures agree with a fresh computation against the exported capture
    doc = _export(scene, clip)
    errors = refine.reprojection_errors(rev.motion, rev.result.camera,
                                        doc["actors"][0]["observations"])
    np.testing.assert_allclose(np.array(arm[solve_apply.ERRORS_PROP]), errors.per_frame, atol=1e-6)
    assert errors.mean < 2.0  # 1 px annotation noise
    assert arm[solve_apply.WORST_FRAME_PROP] == errors.worst_frame
    # the per-frame error is an F-Curve of the armature (graph editor)
    from videomocap.videomocap_addon import keyframes as kf
    values = kf.read_fcurve_values(kf.assigned_fcurves(arm), f'["{solve_apply.ERROR_PROP}"]', 0,
                                   [conv.clip_to_scene_frame(clip, f) for f in keyframes])
    np.testing.assert_allclose(values, errors.per_frame, atol=1e-4)


def test_jump_to_worst_frame(clip):
    scene = bpy.context.scene
    arm = _solve_key_poses()
    errors = np.array(arm[solve_apply.ERRORS_PROP])
    worst = solve_apply.review(arm).frames[int(np.nanargmax(errors))]
    scene.frame_set(1)
    assert bpy.ops.videomocap.jump_worst_frame() == {'FINISHED'}
    assert scene.frame_current == conv.clip_to_scene_frame(clip, worst)
    assert bpy.ops.videomocap.jump_worst_frame(frame=30) == {'FINISHED'}
    assert scene.frame_current == conv.clip_to_scene_frame(clip, 30)


def test_overlay_geometry_lands_on_the_markers(clip):
    scene = bpy.context.scene
    _solve_key_poses()
    scene.frame_set(conv.clip_to_scene_frame(clip, 30))
    (geo,) = overlay_review.review_geometry(scene, clip)
    assert geo.actor == ACTOR and geo.active and geo.frame == 30
    assert len(geo.bones) == len(names.BONES)
    assert len(geo.errors) >= 12
    assert max(px for *_, px in geo.errors) < 6.0
    assert np.median([px for *_, px in geo.errors]) < 2.0
    scene.frame_set(conv.clip_to_scene_frame(clip, 31))  # no key pose there
    assert overlay_review.review_geometry(scene, clip) == []


def test_unbuilt_stage_reports_and_keeps_the_previous_result(clip):
    scene = bpy.context.scene
    _solve_key_poses()
    before = snapshot(scene)
    for op, stage in ((bpy.ops.videomocap.interpolate, "interpolation"),
                      (bpy.ops.videomocap.track_joints, "track"),
                      (bpy.ops.videomocap.solve_all, "track")):
        if stages.is_built(stage):
            continue
        with pytest.raises(RuntimeError, match=f"stage '{stage}' is not built yet"):
            op()
        assert snapshot(scene) == before
    assert jobs.active_job() is None


def test_cancel_leaves_the_scene_as_it_was(clip):
    scene = bpy.context.scene
    before = snapshot(scene)
    job, plan, _ = solve_apply.prepare(bpy.context, "KEYFRAMES", clip, [ACTOR])
    jobs.start_job(job)
    pid = job.pid
    assert pid is not None and job.is_process_alive()
    job.cancel(wait=True)
    assert job.state == jobs.CANCELLED and not job.is_process_alive()
    assert job.returncode in (-signal.SIGTERM, -signal.SIGKILL, 1)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # reaped: no such process any more
    assert not os.path.exists(plan.result_path)
    reports = Reports()
    assert solve_ops.finish_job(reports, bpy.context, job, plan) == {'CANCELLED'}
    assert reports.lines[-1] == ("WARNING", "Key Poses: cancelled by the user; nothing was changed")
    assert snapshot(scene) == before
    assert not os.path.exists(job.workdir) and jobs.active_job() is None
    assert jobs.last_outcome["state"] == jobs.CANCELLED


def test_invalid_capture_fails_with_exit_2_and_keeps_the_result(clip, tmp_path):
    scene = bpy.context.scene
    arm = _solve_key_poses()
    before = snapshot(scene)
    bad = _export(scene, clip)
    bad["actors"][0]["keyframes"] = [1]
    path = str(tmp_path / "bad.json")
    with open(path, "w") as fh:
        json.dump(bad, fh)
    job, plan, _ = solve_apply.prepare(bpy.context, "KEYFRAMES", clip, [ACTOR])
    job.steps[0].args[1] = path  # the same job, on a capture the solvers reject
    jobs.start_job(job)
    assert jobs.run_blocking(job, timeout=60) == jobs.FAILED
    assert job.returncode == 2
    assert "actors[0].keyframes" in job.error and "at least two keyframes" in job.error
    with pytest.raises(solve_apply.ApplyError):
        solve_apply.apply(bpy.context, job, plan)
    reports = Reports()
    assert solve_ops.finish_job(reports, bpy.context, job, plan) == {'CANCELLED'}
    assert reports.levels()[-1] == "ERROR" and "keyframes" in reports.lines[-1][1]
    assert snapshot(scene) == before
    assert solve_apply.result_armature(ACTOR) == arm

    # the operator refuses an annotation the export rejects, and changes nothing
    actor = clip.videomocap.actors[ACTOR]
    for frame in [k.frame for k in actor.keyframes][1:]:
        annotation.unmark_keyframe(clip, actor, frame)
    before = snapshot(scene)
    with pytest.raises(RuntimeError, match="keyframes"):
        bpy.ops.videomocap.solve_key_poses()
    assert snapshot(scene) == before


# ---------------------------------------------------------------- tracked markers

def test_merge_tracked_replaces_only_non_keyed_markers(clip):
    scene = bpy.context.scene
    obj = clip.tracking.objects[ACTOR]
    doc = _export(scene, clip)
    tracked = copy.deepcopy(doc)
    rows = tracked["actors"][0]["observations"]
    # the tracker moved every "track" observation of the left knee by 3 px and lost it at 20..22
    moved = [dict(o, uv=[o["uv"][0] + 3.0, o["uv"][1]], weight=0.25 + 0.01 * (o["frame"] % 50))
             for o in rows
             if o["point"] == "knee.L" and o["source"] == "track" and not 20 <= o["frame"] <= 22]
    lost = [o["frame"] for o in rows if o["point"] == "knee.L" and o["source"] == "track"
            and 20 <= o["frame"] <= 22]
    assert moved and lost
    tracked["actors"][0]["observations"] = [o for o in rows if o["point"] != "knee.L"
                                            or o["source"] != "track"] + moved
    # a keyed marker where the tracker also reports one stays the user's
    key_frame = doc["actors"][0]["keyframes"][1]
    tracked["actors"][0]["observations"].append(
        {"point": "knee.L", "frame": key_frame, "uv": [10.0, 10.0], "source": "track"})
    key_before = tuple(obj.tracks["knee.L"].markers.find_frame(key_frame, exact=True).co)
    ankle_before = [tuple(m.co) for m in obj.tracks["ankle.L"].markers]

    counts = solve_apply.merge_tracked(clip, capture_io.validate(tracked), {ACTOR: ["knee.L"]})
    assert counts == {ACTOR: len(moved)}
    knee = obj.tracks["knee.L"]
    assert tuple(knee.markers.find_frame(key_frame, exact=True).co) == key_before
    assert all(knee.markers.find_frame(f, exact=True) is None for f in lost)
    assert [tuple(m.co) for m in obj.tracks["ankle.L"].markers] == ankle_before
    again = _export(scene, clip)
    for o in moved[:5]:
        got = _observation(again, "knee.L", o["frame"])
        assert got["source"] == "track"
        np.testing.assert_allclose(got["uv"], o["uv"], atol=1e-3)
    # the tracker's confidence comes back with every tracked marker, not with the keyed one
    for o in moved:
        assert _observation(again, "knee.L", o["frame"])["weight"] == pytest.approx(o["weight"])
    assert "weight" not in _observation(again, "knee.L", key_frame)
    # a marker the user moves is keyed: it weighs 1 again
    f = moved[0]["frame"]
    knee.markers.find_frame(f, exact=True).is_keyed = True
    assert "weight" not in _observation(_export(scene, clip), "knee.L", f)


# ---------------------------------------------------------------- refinement

def test_drag_joint_writes_a_drag_observation(clip):
    scene = bpy.context.scene
    obj = clip.tracking.objects[ACTOR]
    doc = _export(scene, clip)
    assert _observation(doc, "knee.L", 20)["source"] == "track"
    keyframes_before = [k.frame for k in clip.videomocap.actors[ACTOR].keyframes]
    assert bpy.ops.videomocap.drag_joint(point="knee.L", frame=20, co=(0.41, 0.37),
                                         resolve=False) == {'FINISHED'}
    m = obj.tracks["knee.L"].markers.find_frame(20, exact=True)
    offset = np.array(obj.tracks["knee.L"].offset)
    assert m.is_keyed and not m.mute
    np.testing.assert_allclose(np.array(m.co) + offset, (0.41, 0.37), atol=1e-6)
    doc = _export(scene, clip)
    obs = _observation(doc, "knee.L", 20)
    assert obs["source"] == "drag"
    lens = conv.lens_from_tracking_camera(clip.tracking.camera, *clip.size)
    np.testing.assert_allclose(obs["uv"], conv.markers_to_capture_uv([(0.41, 0.37)], *clip.size,
                                                                      lens)[0], atol=1e-3)
    assert [k.frame for k in clip.videomocap.actors[ACTOR].keyframes] == keyframes_before
    # on a keyframe the same gesture corrects the keyframe's annotation
    assert bpy.ops.videomocap.drag_joint(point="wrist.R", frame=keyframes_before[1],
                                         co=(0.5, 0.5), resolve=False) == {'FINISHED'}
    assert _observation(_export(scene, clip), "wrist.R", keyframes_before[1])["source"] == "key"
    with pytest.raises(RuntimeError, match="outside the frame"):
        bpy.ops.videomocap.drag_joint(point="knee.L", frame=20, co=(1.2, 0.5), resolve=False)


def test_drag_at_a_keyframe_re_solves_only_its_segments(clip):
    scene = bpy.context.scene
    arm = _solve_key_poses()
    old = solve_apply.review(arm)
    keys = old.frames.tolist()           # key poses: 1, 16, 30, 45, 59, 74
    k = keys[2]
    co_before = solve_apply.reprojected_markers(clip, old, k)
    target = co_before[names.POINT_INDEX["knee.L"]] + (12.0 / clip.size[0], 0.0)

    assert bpy.ops.videomocap.drag_joint(point="knee.L", frame=k, co=tuple(target)) == {'FINISHED'}
    new_arm = solve_apply.result_armature(ACTOR)
    new = solve_apply.review(new_arm)
    assert new.frames.tolist() == keys
    changed = [f for i, f in enumerate(keys)
               if not np.array_equal(new.motion.joints_world[i], old.motion.joints_world[i])]
    assert changed == [k]     # 16 and 45 are kept: their other segments were not re-solved
    knee = names.POINT_INDEX["knee.L"]
    moved = solve_apply.reprojected_markers(clip, new, k)[knee]
    assert np.linalg.norm(moved - target) < np.linalg.norm(co_before[knee] - target)
    assert "re-solved" in new.motion.diagnostics["message"]

    # a drag between keyframes of a key-poses-only result has nothing to re-solve yet
    with pytest.raises(RuntimeError, match="key poses only"):
        bpy.ops.videomocap.drag_joint(point="knee.L", frame=k + 3, co=tuple(target))
    assert solve_apply.result_armature(ACTOR) == new_arm
    assert obj_marker_keyed(clip, "knee.L", k + 3)   # the correction itself is kept


def obj_marker_keyed(clip, point, frame):
    m = clip.tracking.objects[ACTOR].tracks[point].markers.find_frame(frame, exact=True)
    return m is not None and m.is_keyed


def test_secondary_keyframe_prefills_and_re_solves(clip):
    scene = bpy.context.scene
    arm = _solve_key_poses()
    actor = clip.videomocap.actors[ACTOR]
    obj = clip.tracking.objects[ACTOR]
    tracked = {p for p in names.POINTS if annotation.point_state(obj, p, 23) == "tracked"}
    assert tracked

    assert bpy.ops.videomocap.make_secondary_keyframe(frame=23, prefill='AUTO') == {'FINISHED'}
    frames = [k.frame for k in actor.keyframes]
    assert 23 in frames and frames == sorted(frames)
    assert {p for p in names.POINTS if annotation.point_state(obj, p, 23) == "placed"} == tracked
    doc = _export(scene, clip)
    assert 23 in doc["actors"][0]["keyframes"]
    assert {o["point"] for o in doc["actors"][0]["observations"]
            if o["frame"] == 23 and o["source"] == "key"} == tracked
    assert solve_apply.result_armature(ACTOR) == arm  # nothing solved yet

    assert bpy.ops.videomocap.resolve_segment(frame=23) == {'FINISHED'}
    new = solve_apply.review(solve_apply.result_armature(ACTOR))
    assert 23 in new.frames.tolist() and len(new.frames) == len(frames)
    assert bpy.ops.videomocap.make_secondary_keyframe(frame=23) == {'CANCELLED'}  # already one


def test_secondary_keyframe_from_the_result(clip):
    arm = _solve_key_poses()
    rev = solve_apply.review(arm)
    actor = clip.videomocap.actors[ACTOR]
    obj = clip.tracking.objects[ACTOR]
    k = rev.frames[2]
    annotation.unmark_keyframe(clip, actor, k)
    for track in obj.tracks:
        if track.markers.find_frame(k, exact=True) is not None:
            track.markers.delete_frame(k)
    assert bpy.ops.videomocap.make_secondary_keyframe(frame=k, prefill='RESULT') == {'FINISHED'}
    expected = solve_apply.reprojected_markers(clip, rev, k)
    placed = annotation.point_positions(obj, k)
    assert set(placed) == set(names.POINTS)
    for p, co in placed.items():
        np.testing.assert_allclose(co, expected[names.POINT_INDEX[p]], atol=1e-6)


# ---------------------------------------------------------------- segment math (no solver)

def _result_doc(frames, camera=None, shift=0.0):
    from videomocap.solvers.skeleton import DOF_NAMES
    n = len(frames)
    joints = np.tile(np.linspace(0, 1, 54).reshape(18, 3), (n, 1, 1)) + shift
    joints += np.arange(n)[:, None, None] * 0.01
    return {
        "format": "videomocap.result/1",
        "camera": camera or {"focal_px": 500.0, "principal_px": [320.0, 180.0],
                             "extrinsics": {"static": {"R": np.eye(3).tolist(), "t": [0, 0, 5]}}},
        "actors": [{
            "name": ACTOR, "points": list(names.POINTS), "bones": list(names.BONES),
            "bone_lengths_m": {b: 0.3 for b in names.BONES}, "mass_kg": 70.0,
            "frames": list(frames), "joints_world": joints.tolist(),
            "root": {"position": joints[:, 0].tolist(), "quaternion_wxyz": [[1, 0, 0, 0]] * n},
            "dofs": {"names": list(DOF_NAMES), "values": np.full((n, len(DOF_NAMES)), shift).tolist()},
            "contact_forces": [{"point": "toe.L", "frames": list(frames),
                                "position": joints[:, 13].tolist(),
                                "force": [[0, 0, 700.0 + shift]] * n}],
            "diagnostics": {"status": "converged", "message": "",
                            "reprojection_px_per_frame": [1.0 + shift] * n},
        }],
    }


def test_segment_for_frame():
    keys = [1, 10, 20, 30]
    assert refine.segment_for_frame(keys, 12) == refine.Segment(12, 10, 20, True, True)
    assert refine.segment_for_frame(keys, 20) == refine.Segment(20, 10, 30, True, False)
    assert refine.segment_for_frame(keys, 1) == refine.Segment(1, 1, 10, False, True)
    assert refine.segment_for_frame(keys, 5) == refine.Segment(5, 1, 10, False, True)
    with pytest.raises(refine.RefineError, match="outside the keyframes 1..30"):
        refine.segment_for_frame(keys, 31)
    with pytest.raises(refine.RefineError, match="at least the first and last"):
        refine.segment_for_frame([4], 4)


def test_warm_request_and_when_a_result_can_seed_it():
    capture = {"actors": [{"name": ACTOR, "keyframes": [1, 10, 20, 30]}]}
    req, seg = refine.warm_request(capture, ACTOR, 12, "c.json", "p.json", "o.json")
    assert req == {"op": "resolve", "capture": "c.json", "previous": "p.json", "output": "o.json",
                   "frames": [10, 20], "refit_keys": []}
    assert seg == refine.Segment(12, 10, 20, True, True)
    req, _ = refine.warm_request(capture, ACTOR, 20, "c.json", "p.json", "o.json")
    assert req["frames"] == [10, 30] and req["refit_keys"] == [20]   # a corrected key pose
    req, _ = refine.warm_request(capture, ACTOR, 12, "c.json", "p.json", "o.json", mu=0.45)
    assert req["mu"] == 0.45 and "force_rate" not in req   # the Solver panel's friction goes along
    req, _ = refine.warm_request(capture, ACTOR, 12, "c.json", "p.json", "o.json", force_rate=15.0)
    assert req["force_rate"] == 15.0                 # and Smooth Forces
    assert "soft_ends" not in req
    req, _ = refine.warm_request(capture, ACTOR, 12, "c.json", "p.json", "o.json", soft_ends=0.0)
    assert req["soft_ends"] == 0.0                   # and Soft Contact Ends off
    with pytest.raises(refine.RefineError, match="outside the keyframes"):
        refine.warm_request(capture, ACTOR, 31, "c.json", "p.json", "o.json")
    with pytest.raises(refine.RefineError, match="no actor 'nobody'"):
        refine.warm_request(capture, "nobody", 12, "c.json", "p.json", "o.json")
    doc = _result_doc(list(range(1, 31)))
    physics = formats.parse_result(copy.deepcopy(doc)).actors[0]
    assert not refine.can_warm_start(physics, [1, 10, 20, 30])      # no torques: not physics
    from videomocap.solvers.skeleton import ACTUATED_DOF_NAMES
    doc["actors"][0]["torques"] = {"names": list(ACTUATED_DOF_NAMES),
                                   "values": np.zeros((30, len(ACTUATED_DOF_NAMES))).tolist()}
    physics = formats.parse_result(copy.deepcopy(doc)).actors[0]
    assert refine.can_warm_start(physics, [1, 10, 20, 30])
    assert not refine.can_warm_start(physics, [1, 10, 20, 31])     # a keyframe beyond the motion
    keys_only = formats.parse_result(_result_doc([1, 10, 20, 30])).actors[0]
    assert not refine.can_warm_start(keys_only, [1, 10, 20, 30])


def test_slice_capture_keeps_the_previous_world(jump):
    capture = copy.deepcopy(jump.capture)
    capture["camera"] = {"focal_px": None, "principal_px": [320.0, 180.0], "extrinsics": None}
    capture["actors"][0]["contacts"] = [{"kind": "ground", "point": "toe.L", "start": 1, "end": 20},
                                       {"kind": "ground", "point": "toe.R", "start": 50, "end": 74}]
    previous = formats.parse_result(_result_doc(range(1, 75)))
    seg = refine.segment_for_frame(capture["actors"][0]["keyframes"], 20)   # 16..30
    part = capture_io.validate(refine.slice_capture(capture, ACTOR, seg, previous.camera))
    assert (part["video"]["frame_start"], part["video"]["frame_end"]) == (16, 30)
    assert part["actors"][0]["keyframes"] == [16, 30]
    assert {o["frame"] for o in part["actors"][0]["observations"]} == set(range(16, 31))
    assert part["actors"][0]["contacts"] == [{"kind": "ground", "point": "toe.L", "start": 16,
                                             "end": 20}]
    assert part["camera"]["focal_px"] == 500.0
    assert part["camera"]["extrinsics"]["static"]["t"] == [0.0, 0.0, 5.0]
    with pytest.raises(refine.RefineError, match="no previous result camera"):
        refine.slice_capture(capture, ACTOR, seg, None)


def test_merge_segment_replaces_only_the_segment():
    previous = formats.parse_result(_result_doc(range(1, 41)))
    segment = formats.parse_result(_result_doc(range(10, 21), shift=1.0))
    seg = refine.Segment(15, 10, 20, keep_lo=True, keep_hi=True)
    merged, notes = refine.merge_segment(previous, segment, ACTOR, seg)
    formats.validate_result(merged)
    a, old = merged.actors[0], previous.actors[0]
    assert a.frames.tolist() == list(range(1, 41))
    inside = (a.frames > 10) & (a.frames < 20)
    np.testing.assert_array_equal(a.joints_world[~inside], old.joints_world[~inside])
    np.testing.assert_array_equal(a.joints_world[inside], segment.actors[0].joints_world[1:-1])
    assert np.all(a.dof_values[inside] == 1.0) and np.all(a.dof_values[~inside] == 0.0)
    (force,) = a.contact_forces
    assert force.frames.tolist() == list(range(1, 41))
    assert np.all(force.force[inside, 2] == 701.0) and np.all(force.force[~inside, 2] == 700.0)
    per = np.array(a.diagnostics["reprojection_px_per_frame"])
    assert np.all(per[inside] == 2.0) and np.all(per[~inside] == 1.0)
    assert a.diagnostics["message"].startswith("frames 10..20 re-solved") and notes == []
    assert a.diagnostics.get("segments") == previous.actors[0].diagnostics.get("segments")
    # the re-solved span's segment entries come from the re-solve, the others stay
    old_segs = [{"frames": [1, 10], "iterations": 5}, {"frames": [10, 20], "iterations": 7},
                {"frames": [20, 40], "iterations": 9}]
    previous.actors[0].diagnostics["segments"] = old_segs
    segment.actors[0].diagnostics["segments"] = [{"frames": [10, 20], "iterations": 3,
                                                   "accel_weight": 600.0}]
    merged, _ = refine.merge_segment(previous, segment, ACTOR, seg)
    assert merged.actors[0].diagnostics["segments"] == [old_segs[0], {
        "frames": [10, 20], "iterations": 3, "accel_weight": 600.0}, old_segs[2]]
    # so do the segments whose motion the images do not show: the span's from the re-solve
    far = {"frames": [20, 40], "reprojection_px_p75": 12.0, "stretch": [25, 30], "airborne": [26, 29]}
    previous.actors[0].diagnostics["image_disagreement"] = [
        {"frames": [10, 20], "reprojection_px_p75": 9.0, "stretch": [12, 14], "airborne": None}, far]
    segment.actors[0].diagnostics["image_disagreement"] = []
    merged, _ = refine.merge_segment(previous, segment, ACTOR, seg)
    assert merged.actors[0].diagnostics["image_disagreement"] == [far]
    del previous.actors[0].diagnostics["image_disagreement"], segment.actors[0].diagnostics["image_disagreement"]
    # a warm re-solve returns the whole motion with its diagnostics merged by the solver:
    # those are kept (force spikes by frame, drifts per segment), the frames still from the span
    whole = formats.parse_result(_result_doc(range(1, 41), shift=1.0))
    whole.actors[0].diagnostics.update(contact_force_spike_frames=[15], segments=old_segs,
                                       resimulation_drift_mm_per_segment=[1.0, 2.0, 3.0])
    merged, _ = refine.merge_segment(previous, whole, ACTOR, seg)
    d = merged.actors[0].diagnostics
    assert d["contact_force_spike_frames"] == [15] and d["segments"] == old_segs
    assert d["resimulation_drift_mm_per_segment"] == [1.0, 2.0, 3.0]
    assert d["message"].startswith("frames 10..20 re-solved")
    inside = (merged.actors[0].frames > 10) & (merged.actors[0].frames < 20)
    assert np.all(merged.actors[0].dof_values[inside] == 1.0)
    assert np.all(merged.actors[0].dof_values[~inside] == 0.0)
    # at the motion's end the boundary keyframe is replaced too
    end = refine.Segment(35, 30, 40, keep_lo=True, keep_hi=False)
    merged, _ = refine.merge_segment(previous, formats.parse_result(_result_doc(range(30, 41), shift=1.0)),
                                     ACTOR, end)
    assert np.all(merged.actors[0].dof_values[merged.actors[0].frames >= 31] == 1.0)
    assert np.all(merged.actors[0].dof_values[merged.actors[0].frames == 30] == 0.0)


# ---------------------------------------------------------------- with the physics stage

needs_physics = pytest.mark.skipif(not stages.is_built("interpolation"),
                                   reason="the interpolation stage is not built yet")


@needs_physics
def test_cancel_during_the_physics_solve(clip):
    scene = bpy.context.scene
    before = snapshot(scene)
    job, plan, _ = solve_apply.prepare(bpy.context, "INTERPOLATE", clip, [ACTOR])
    jobs.start_job(job)
    while not job.poll() and job.fraction < 0.3:   # into the interpolation stage
        time.sleep(0.05)
    assert job.state == jobs.RUNNING, job.error
    job.cancel(wait=True)
    assert job.state == jobs.CANCELLED and not job.is_process_alive()
    assert job.returncode != 0 and not os.path.exists(plan.result_path)
    assert solve_ops.finish_job(Reports(), bpy.context, job, plan) == {'CANCELLED'}
    assert snapshot(scene) == before


@needs_physics
def test_interpolate_then_drag_re_solves_one_segment(clip):
    scene = bpy.context.scene
    assert bpy.ops.videomocap.interpolate() == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    old = solve_apply.review(arm)
    assert old.frames.tolist() == list(range(1, 75))
    assert [o for o in bpy.data.objects if o.get("videomocap_actor") == ACTOR
            and o.get("videomocap_role") == "force"], "no force empties"
    co = solve_apply.reprojected_markers(clip, old, 20)[names.POINT_INDEX["knee.L"]]
    target = co + (10.0 / clip.size[0], 0.0)

    assert bpy.ops.videomocap.drag_joint(point="knee.L", frame=20, co=tuple(target)) == {'FINISHED'}
    assert _observation(_export(scene, clip), "knee.L", 20)["source"] == "drag"
    new = solve_apply.review(solve_apply.result_armature(ACTOR))
    assert new.frames.tolist() == old.frames.tolist()
    same = np.all(new.motion.joints_world == old.motion.joints_world, axis=(1, 2))
    assert same[old.frames <= 16].all() and same[old.frames >= 30].all()
    assert not same[(old.frames > 16) & (old.frames < 30)].any()
    knee = names.POINT_INDEX["knee.L"]
    moved = solve_apply.reprojected_markers(clip, new, 20)[knee]
    assert np.linalg.norm(moved - target) < np.linalg.norm(co - target)


# ---------------------------------------------------------------- warm re-solves (solver server)

def _stored_doc(arm):
    return json.loads(arm[solve_apply.RESULT_PROP])


def _frame_rows(doc):
    """Per frame, the JSON text of every per-frame value of a one-actor result document."""
    a = doc["actors"][0]
    out = {}
    for i, f in enumerate(a["frames"]):
        row = [a["joints_world"][i], a["root"]["position"][i], a["root"]["quaternion_wxyz"][i],
               a["dofs"]["values"][i], a["torques"]["values"][i]]
        for c in a["contact_forces"]:
            if f in c["frames"]:
                k = c["frames"].index(f)
                row.append([c["point"], c["position"][k], c["force"][k]])
        out[f] = json.dumps(row)
    return out


@needs_physics
def test_warm_re_solve_holds_the_skeleton_and_the_other_frames(clip):
    assert bpy.ops.videomocap.interpolate() == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    old_doc = _stored_doc(arm)
    old = solve_apply.review(arm)
    co = solve_apply.reprojected_markers(clip, old, 20)[names.POINT_INDEX["knee.L"]]
    assert bpy.ops.videomocap.drag_joint(point="knee.L", frame=20, co=tuple(co + (10.0 / clip.size[0], 0.0)),
                                         resolve=False) == {'FINISHED'}
    job, plan, _ = solve_ops.prepare_segment(bpy.context, clip, ACTOR, 20)
    assert isinstance(job, jobs.ServerJob) and job.request["frames"] == [16, 30]
    job.cleanup()

    reports = Reports()
    assert solve_ops.run_segment_now(reports, bpy.context, clip, ACTOR, 20) == {'FINISHED'}
    server = jobs.solver_server()
    pid = server.pid
    assert server.alive()
    assert any("bone lengths held" in t for _, t in reports.lines), reports.lines
    new_doc = _stored_doc(solve_apply.result_armature(ACTOR))
    assert new_doc["actors"][0]["bone_lengths_m"] == old_doc["actors"][0]["bone_lengths_m"]
    assert new_doc["actors"][0]["diagnostics"]["resolved_frames"] == [16, 30]
    before, after = _frame_rows(old_doc), _frame_rows(new_doc)
    assert sorted(before) == sorted(after)
    assert all(after[f] == before[f] for f in before if f < 16 or f > 30)
    assert all(after[f] != before[f] for f in before if 16 < f < 30)

    # a correction at a keyframe re-fits its key pose, in the same solver process
    k = 30
    co = solve_apply.reprojected_markers(clip, solve_apply.review(solve_apply.result_armature(ACTOR)),
                                         k)[names.POINT_INDEX["wrist.R"]]
    assert bpy.ops.videomocap.drag_joint(point="wrist.R", frame=k,
                                         co=tuple(co + (0.0, 8.0 / clip.size[1]))) == {'FINISHED'}
    assert server.pid == pid and server.alive()
    third = _stored_doc(solve_apply.result_armature(ACTOR))
    assert third["actors"][0]["diagnostics"]["resolved_frames"] == [16, 45]
    assert third["actors"][0]["bone_lengths_m"] == old_doc["actors"][0]["bone_lengths_m"]
    rows = _frame_rows(third)
    assert all(rows[f] == after[f] for f in after if f < 16 or f > 45)
    # opening another file stops the solver process (the next re-solve starts a new one)
    bpy.ops.wm.read_homefile(use_empty=True)
    assert not server.alive()


@needs_physics
def test_warm_re_solve_cancel_keeps_everything(clip):
    scene = bpy.context.scene
    assert bpy.ops.videomocap.interpolate() == {'FINISHED'}
    assert bpy.ops.videomocap.drag_joint(point="knee.L", frame=20, co=(0.45, 0.4),
                                         resolve=False) == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    stored = arm[solve_apply.RESULT_PROP]
    before = snapshot(scene)
    job, plan, _ = solve_ops.prepare_segment(bpy.context, clip, ACTOR, 20)
    jobs.start_job(job)
    t0 = time.monotonic()
    while not job.poll() and not job.messages and job.fraction <= 0.0 and time.monotonic() - t0 < 60:
        time.sleep(0.02)    # until the server works on it
    assert job.state == jobs.RUNNING, job.error
    job.cancel(wait=True)
    assert job.state == jobs.CANCELLED, job.error
    assert not os.path.exists(plan.result_path)
    assert solve_ops.finish_job(Reports(), bpy.context, job, plan) == {'CANCELLED'}
    assert snapshot(scene) == before
    assert solve_apply.result_armature(ACTOR)[solve_apply.RESULT_PROP] == stored
    server = jobs.solver_server()
    assert server.alive()
    pid = server.pid
    # the server stays and serves the next request
    assert solve_ops.run_segment_now(Reports(), bpy.context, clip, ACTOR, 20) == {'FINISHED'}
    assert server.pid == pid
    assert solve_apply.result_armature(ACTOR)[solve_apply.RESULT_PROP] != stored


@needs_physics
def test_warm_secondary_keyframe_splits_its_segment_with_the_lengths_held(clip):
    assert bpy.ops.videomocap.interpolate() == {'FINISHED'}
    old_doc = _stored_doc(solve_apply.result_armature(ACTOR))
    assert bpy.ops.videomocap.make_secondary_keyframe(frame=23, prefill='AUTO', resolve=True) \
        == {'FINISHED'}
    new_doc = _stored_doc(solve_apply.result_armature(ACTOR))
    d = new_doc["actors"][0]["diagnostics"]
    assert d["resolved_frames"] == [16, 30]
    assert [16, 23] in [s["frames"] for s in d["segments"]] and \
        [23, 30] in [s["frames"] for s in d["segments"]]
    assert new_doc["actors"][0]["bone_lengths_m"] == old_doc["actors"][0]["bone_lengths_m"]
    before, after = _frame_rows(old_doc), _frame_rows(new_doc)
    assert all(after[f] == before[f] for f in before if f < 16 or f > 30)


@needs_physics
def test_warm_re_solve_failure_is_reported_and_changes_nothing(clip):
    scene = bpy.context.scene
    assert bpy.ops.videomocap.interpolate() == {'FINISHED'}
    before = snapshot(scene)
    job, plan, _ = solve_ops.prepare_segment(bpy.context, clip, ACTOR, 20)
    job.request["frames"] = [500, 600]          # what a stale request could ask
    jobs.start_job(job)
    assert jobs.run_blocking(job, timeout=120) == jobs.FAILED
    assert "--frames: 500..600 is outside" in job.error, job.error
    reports = Reports()
    assert solve_ops.finish_job(reports, bpy.context, job, plan) == {'CANCELLED'}
    assert reports.levels()[-1] == "ERROR" and "outside" in reports.lines[-1][1]
    assert snapshot(scene) == before
    assert jobs.solver_server().alive()


def _markers_by_frame(clip, point):
    track = clip.tracking.objects[ACTOR].tracks[point]
    return {m.frame: (round(m.co[0], 7), round(m.co[1], 7), m.mute, m.is_keyed) for m in track.markers}


def test_track_current_segment_leaves_the_other_segments_alone(clip, jump):
    scene = bpy.context.scene
    keys = sorted(jump.capture["actors"][0]["keyframes"])
    assert len(keys) >= 3
    lo, hi = keys[0], keys[1]
    scene.frame_set(conv.clip_to_scene_frame(clip, (lo + hi) // 2))
    before = {p: _markers_by_frame(clip, p) for p in ("knee.L", "wrist.R")}
    assert bpy.ops.videomocap.track_joints(mode="POINTS", points={"knee.L"}, segments="CURRENT") \
        == {'FINISHED'}
    after = {p: _markers_by_frame(clip, p) for p in ("knee.L", "wrist.R")}
    assert after["wrist.R"] == before["wrist.R"]          # not a chosen point
    outside = {f: v for f, v in before["knee.L"].items() if not lo < f < hi}
    assert {f: v for f, v in after["knee.L"].items() if not lo < f < hi} == outside
    # the video is black: the segment's tracks changed (re-tracked), the keyframes' markers did not
    inside_before = {f: v for f, v in before["knee.L"].items() if lo < f < hi}
    inside_after = {f: v for f, v in after["knee.L"].items() if lo < f < hi}
    assert inside_after != inside_before
    assert all(after["knee.L"][k] == before["knee.L"][k] for k in (lo, hi))


def test_solver_settings_reach_the_physics_command(clip):
    """Friction and the key-pose mode of the Solver panel are passed to the physics."""
    context = bpy.context
    settings = context.scene.videomocap
    job, plan, _ = solve_apply.prepare(context, "INTERPOLATE", clip, [ACTOR])
    try:
        args = job.steps[0].args
        assert args[args.index("--mu") + 1] == "0.8" and "--key-poses" not in args
        assert "--soft-ends" not in args and "--loosen" not in args     # the solver's defaults
    finally:
        job.cleanup()
    # Soft Contact Ends and Auto Smoothing off: the paper's plain method
    settings.soft_contact_ends = settings.adaptive_smoothing = False
    job, plan, _ = solve_apply.prepare(context, "INTERPOLATE", clip, [ACTOR])
    try:
        args = job.steps[0].args
        assert args[args.index("--soft-ends") + 1] == "0" and args[args.index("--loosen") + 1] == "0"
    finally:
        job.cleanup()
    assert solve_apply.soft_ends(settings) == 0.0
    settings.soft_contact_ends = settings.adaptive_smoothing = True
    assert solve_apply.soft_ends(settings) is None
    settings.friction_mu = 0.5
    for mode, key_poses, rate in (('HELD', "hard", None), ('REFINED', "refit", 15.0)):
        settings.physics_mode = mode
        for kind in ("INTERPOLATE", "ALL"):
            job, plan, _ = solve_apply.prepare(context, kind, clip, [ACTOR])
            try:
                args = job.steps[-1].args
                assert args[args.index("--mu") + 1] == "0.5"
                assert args[args.index("--key-poses") + 1] == key_poses
                if rate is None:
                    assert "--force-rate" not in args
                else:
                    assert float(args[args.index("--force-rate") + 1]) == rate
            finally:
                job.cleanup()
    settings.use_physics = False                     # key poses only: no physics options
    job, plan, _ = solve_apply.prepare(context, "ALL", clip, [ACTOR])
    try:
        assert "--mu" not in job.steps[-1].args
    finally:
        job.cleanup()
