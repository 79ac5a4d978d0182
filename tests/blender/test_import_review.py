"""Review of a result imported from a file (File > Import > VideoMocap Result), bpy module.

The scene: the procedural jump of ``solvers.scenes`` seen by a known static camera,
annotated at its keyframes with tracked markers in between (0.5 px tracking noise,
1 px annotation noise), imported into a clip of a generated (black) video. The
result file holds the jump's TRUE motion in that camera, so its reprojection
error at each frame is the distance between the capture's 2D observations and the
true joints' noise-free projections (``ground_truth.uv``): an expectation computed
here without the add-on's projection code.
"""

import copy
import json

import bpy
import numpy as np
import pytest

from videomocap.solvers import names
from videomocap.solvers.scenes import scene as scenes
from videomocap.videomocap_addon import capture_io, keyframes, overlay_review, solve_apply
from videomocap.videomocap_addon import conversions as conv

from test_solve_jobs import load_clip  # noqa: E402  (tests/blender is on sys.path)

ACTOR = "athlete"


@pytest.fixture(scope="module")
def jump():
    return scenes.make_scene("jump", "static_known", render=False, track_noise_px=0.5, seed=1)


@pytest.fixture(scope="module")
def result_file(jump, tmp_path_factory):
    """A result document of the true motion, written to a file."""
    from videomocap.solvers.skeleton import DOF_NAMES
    gt = jump.ground_truth
    n = len(gt.frames)
    doc = {
        "format": "videomocap.result/1",
        "camera": copy.deepcopy(jump.capture["camera"]),
        "actors": [{
            "name": ACTOR, "points": list(names.POINTS), "bones": list(names.BONES),
            "bone_lengths_m": {b: float(v) for b, v in zip(names.BONES, gt.lengths)},
            "mass_kg": 70.0, "frames": [int(f) for f in gt.frames],
            "joints_world": gt.points.tolist(),
            "root": {"position": gt.points[:, 0].tolist(),
                     "quaternion_wxyz": [[1.0, 0.0, 0.0, 0.0]] * n},
            "dofs": {"names": list(DOF_NAMES), "values": gt.q.tolist()},
            "contact_forces": [],
            "diagnostics": {"status": "converged", "message": ""},
        }],
    }
    path = tmp_path_factory.mktemp("result") / "true_motion.json"
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.fixture(scope="module")
def expected(jump):
    """Per result frame: the mean distance (px) of the observations to the true projections."""
    gt = jump.ground_truth
    index = {int(f): i for i, f in enumerate(gt.frames)}
    per = {}
    for o in jump.capture["actors"][0]["observations"]:
        i = index[int(o["frame"])]
        truth = gt.uv[i, names.POINT_INDEX[o["point"]]]
        per.setdefault(i, []).append(np.hypot(*(np.asarray(o["uv"]) - truth)))
    out = np.full(len(gt.frames), np.nan)
    for i, d in per.items():
        out[i] = np.mean(d)
    return out


def _markers(clip):
    return sorted((o.name, t.name, m.frame, round(m.co[0], 7), round(m.co[1], 7), m.mute,
                   m.is_keyed)
                  for o in clip.tracking.objects for t in o.tracks for m in t.markers)


def _check_review(clip, arm, expected):
    """The review data on ``arm`` is the expected one, and what uses it works."""
    scene = bpy.context.scene
    stored = np.array(arm[solve_apply.ERRORS_PROP], dtype=float)
    assert np.array_equal(np.isnan(stored), np.isnan(expected))
    np.testing.assert_allclose(stored[~np.isnan(stored)], expected[~np.isnan(expected)],
                               atol=1e-3)
    frames = solve_apply.review(arm).frames
    worst = int(frames[int(np.nanargmax(expected))])
    assert arm[solve_apply.WORST_FRAME_PROP] == worst
    # the per-frame error is keyed on the armature (graph editor)
    observed = ~np.isnan(expected)
    values = keyframes.read_fcurve_values(
        keyframes.assigned_fcurves(arm), f'["{solve_apply.ERROR_PROP}"]', 0,
        [conv.clip_to_scene_frame(clip, int(f)) for f in frames[observed]])
    np.testing.assert_allclose(values, expected[observed], atol=1e-4)
    # Jump to Worst Frame goes there; the overlay shows that frame's error
    scene.frame_set(1)
    assert bpy.ops.videomocap.jump_worst_frame() == {'FINISHED'}
    assert scene.frame_current == conv.clip_to_scene_frame(clip, worst)
    (geo,) = overlay_review.review_geometry(scene, clip)
    assert geo.actor == ACTOR and geo.frame == worst
    assert len(geo.bones) == len(names.BONES)
    assert geo.frame_error == pytest.approx(np.nanmax(expected), abs=1e-3)
    assert geo.worst_frame == worst


def test_imported_with_its_clip_active(addon, empty_scene, tmp_path, jump, result_file,
                                       expected):
    clip = load_clip(empty_scene, tmp_path, jump)
    before = _markers(clip)
    assert bpy.ops.videomocap.import_result(filepath=result_file) == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    # the noise of the annotation and the tracks, not a projection mistake
    assert 0.2 < np.nanmean(expected) < 1.5
    _check_review(clip, arm, expected)
    assert overlay_review.pending_reviews(clip) == []
    assert _markers(clip) == before  # the annotation is only read


def test_imported_before_the_clip_is_scored_when_the_clip_comes(addon, empty_scene, tmp_path,
                                                                jump, result_file, expected):
    scene = empty_scene
    assert scene.active_clip is None
    assert bpy.ops.videomocap.import_result(filepath=result_file) == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    rev = solve_apply.review(arm)
    assert rev is not None and rev.errors is None  # nothing to score against yet
    stored_result = arm[solve_apply.RESULT_PROP]

    clip = load_clip(scene, tmp_path, jump)
    assert overlay_review.pending_reviews(clip) == [arm]
    # before it is scored, the worst frame is unknown
    with pytest.raises(RuntimeError, match="no frame of the result has a 2D marker"):
        bpy.ops.videomocap.jump_worst_frame()
    before = _markers(clip)
    errors = overlay_review.review_from_clip(scene, clip, arm)
    assert errors is not None and errors.observed.sum() == np.sum(~np.isnan(expected))
    assert arm[solve_apply.RESULT_PROP] == stored_result  # the result itself is kept
    assert _markers(clip) == before
    _check_review(clip, arm, expected)
    assert overlay_review.pending_reviews(clip) == []


def test_a_clip_without_that_actor_leaves_the_result_unscored(addon, empty_scene, tmp_path,
                                                              jump, result_file):
    scene = empty_scene
    assert bpy.ops.videomocap.import_result(filepath=result_file) == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    other = copy.deepcopy(jump)
    other.capture["actors"][0]["name"] = "someone else"
    clip = load_clip(scene, tmp_path, other)
    assert overlay_review.pending_reviews(clip) == []
    assert overlay_review.review_geometry(scene, clip) == []  # nothing drawn for that clip
    assert solve_apply.review(arm).errors is None


def test_markers_on_other_frames_score_nothing_and_are_not_retried(addon, empty_scene, tmp_path,
                                                                   jump, result_file):
    scene = empty_scene
    assert bpy.ops.videomocap.import_result(filepath=result_file) == {'FINISHED'}
    arm = solve_apply.result_armature(ACTOR)
    clip = load_clip(scene, tmp_path, jump)
    obj = capture_io.tracking_object(clip, ACTOR)
    for track in obj.tracks:  # every marker disabled: nothing observed
        for m in track.markers:
            m.mute = True
    assert overlay_review.pending_reviews(clip) == [arm]
    assert overlay_review.review_from_clip(scene, clip, arm) is None
    assert solve_apply.review(arm).errors is None
    assert overlay_review.pending_reviews(clip) == []   # until the markers change
    obj.tracks[names.POINTS[0]].markers.find_frame(30, exact=True).mute = False
    assert overlay_review.pending_reviews(clip) == [arm]
    errors = overlay_review.review_from_clip(scene, clip, arm)
    assert errors is not None and errors.observed.sum() == 1
    assert int(errors.frames[errors.observed][0]) == 30
