"""Focal Length from Lines (Camera panel) on the generated clip: floor lines projected
through the scene's own camera are placed as the user would place them (Add Line, then
the markers moved onto the edges), and the measured focal length becomes the clip's.
"""

import importlib.util
from pathlib import Path

import bpy
import numpy as np
import pytest

from videomocap.solvers import names
from videomocap.solvers.scenes.projection import project_camera_points
from videomocap.videomocap_addon import capture_io, scene_lines

_spec = importlib.util.spec_from_file_location(
    "_vm_test_load", Path(__file__).resolve().parents[1] / "helpers" / "load.py")
_load = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_load)
h = _load.helper("annotation_scene")


@pytest.fixture
def clip(empty_scene, gen):
    return h.load_clip(gen)


def _floor_edges(gen, offsets=(-0.6, 0.6)):
    """Floor edges along each world axis (A along y, B along x) around the actor, one per
    offset (m), as normalised marker coordinates (n, 2, 2), each inside the frame."""
    cam = gen.camera
    # a square of floor a little beyond the actor, seen from the camera
    eye = -cam.R[0].T @ cam.t[0]
    centre = gen.motion.points[:, 0, :2].mean(axis=0)
    away = (centre - eye[:2]) / np.linalg.norm(centre - eye[:2])
    centre = centre + 1.0 * away
    a = [[[centre[0] + dx, centre[1] - 0.7, 0.0], [centre[0] + dx, centre[1] + 0.7, 0.0]]
         for dx in offsets]
    b = [[[centre[0] - 0.7, centre[1] + dy, 0.0], [centre[0] + 0.7, centre[1] + dy, 0.0]]
         for dy in offsets]
    out = []
    for lines in (a, b):
        Xc = np.array(lines) @ cam.R[0].T + cam.t[0]
        uv = project_camera_points(Xc[None], cam.focal_px[:1], cam.principal_px)[0]
        co = np.stack([uv[..., 0] / h.WIDTH, 1.0 - uv[..., 1] / h.HEIGHT], axis=-1)
        assert np.all((co > 0) & (co < 1)), "an edge leaves the frame: move the edges"
        out.append(co)
    return out


def _place(clip, name, co, frame=1):
    obj = scene_lines.lines_object(clip)
    for end, c in zip(("start", "end"), co):
        obj.tracks[f"{name}.{end}"].markers.find_frame(frame, exact=False).co = tuple(c)


def _mark_lines(clip, gen, n_b=2):
    edges = _floor_edges(gen)
    bpy.context.scene.frame_set(1)
    for direction, co in zip("AB", edges):
        for i, seg in enumerate(co[: (2 if direction == "A" else n_b)], start=1):
            assert bpy.ops.videomocap.add_line(direction=direction) == {'FINISHED'}
            _place(clip, f"{direction}{i}", seg)


def test_lines_measure_the_focal_length_and_set_it(clip, gen):
    settings = bpy.context.scene.videomocap
    assert settings.camera_mode == "STATIC_UNKNOWN_FOCAL"
    tcam = clip.tracking.camera
    before = tcam.focal_length_pixels
    _mark_lines(clip, gen)
    assert scene_lines.line_counts(clip, 1) == (2, 2)
    # lines count at later frames too (a static camera), and are no actor
    assert scene_lines.line_counts(clip, 30) == (2, 2)
    assert len(clip.videomocap.actors) == 0
    assert bpy.ops.videomocap.focal_from_lines() == {'FINISHED'}
    truth = float(gen.camera.focal_px[0])
    assert abs(before - truth) > 0.05 * truth
    assert tcam.focal_length_pixels == pytest.approx(truth, rel=2e-3)
    assert settings.camera_mode == "STATIC_KNOWN"
    assert clip.videomocap.lines_focal.startswith(f"{truth:.0f} px, ±")
    # the exported capture carries it, and the lines are no actor of it
    assert bpy.ops.videomocap.actor_add(name="athlete", mass_kg=70.0) == {'FINISHED'}
    for f in (1, 30):
        assert bpy.ops.videomocap.keyframe_toggle(frame=f) == {'FINISHED'}
        h.annotate_keyframe(clip, gen, f)
    # floor edges are horizontal: their plane's normal is the world's up, measured too
    up_true = gen.camera.R[0] @ np.array([0.0, 0.0, 1.0])
    assert clip.videomocap.has_world_up
    assert np.degrees(np.arccos(min(1.0, float(np.dot(clip.videomocap.world_up, up_true))))) < 0.2
    assert clip.videomocap.world_up_sigma_deg >= 0.2
    doc, _ = capture_io.export_capture(bpy.context.scene, clip)
    assert doc["camera"]["focal_px"] == pytest.approx(truth, rel=2e-3)
    assert doc["camera"]["world_up"]["direction"] == pytest.approx(list(up_true), abs=4e-3)
    assert doc["camera"]["world_up"]["sigma_deg"] == pytest.approx(clip.videomocap.world_up_sigma_deg)
    # and an import gives it back
    clip.videomocap.has_world_up = False
    capture_io.import_capture(bpy.context.scene, clip, doc)
    assert clip.videomocap.has_world_up
    assert tuple(clip.videomocap.world_up) == pytest.approx(doc["camera"]["world_up"]["direction"], abs=1e-6)
    assert [a["name"] for a in doc["actors"]] == ["athlete"]
    observed = {o["point"] for o in doc["actors"][0]["observations"]}
    assert observed and observed <= set(names.POINTS)


def test_focal_from_lines_undoes(clip, gen):
    h.start_undo()
    _mark_lines(clip, gen)
    bpy.ops.ed.undo_push(message="lines marked")
    name = clip.name
    before = bpy.data.movieclips[name].tracking.camera.focal_length_pixels
    assert bpy.ops.videomocap.focal_from_lines('EXEC_DEFAULT', True) == {'FINISHED'}
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_KNOWN"
    assert bpy.ops.ed.undo() == {'FINISHED'}
    assert bpy.data.movieclips[name].tracking.camera.focal_length_pixels == pytest.approx(before)
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_UNKNOWN_FOCAL"
    assert bpy.data.movieclips[name].videomocap.lines_focal == ""
    assert not bpy.data.movieclips[name].videomocap.has_world_up


def test_too_few_or_half_lines_are_refused_and_change_nothing(clip, gen):
    _mark_lines(clip, gen, n_b=1)
    with pytest.raises(RuntimeError, match=r"at least 2 lines of each direction \(now A 2, B 1\)"):
        bpy.ops.videomocap.focal_from_lines()
    # a line with one end (a marker added by hand): named in the error
    obj = scene_lines.lines_object(clip)
    obj.tracks.new(name="B2.start", frame=1).markers.find_frame(1).co = (0.4, 0.5)
    with pytest.raises(scene_lines.LinesError, match="line B2 has no end marker"):
        scene_lines.read_line_markers(clip, 1)
    assert scene_lines.line_counts(clip, 1) == (2, 1)
    focal = clip.tracking.camera.focal_length_pixels
    with pytest.raises(RuntimeError, match=r"now A 2, B 1"):
        bpy.ops.videomocap.focal_from_lines()
    # with a third complete line the half one stops the measurement, named
    bpy.ops.videomocap.add_line(direction="B")
    _place(clip, "B3", _floor_edges(gen)[1][1])
    assert scene_lines.line_counts(clip, 1) == (2, 2)
    with pytest.raises(RuntimeError, match="line B2 has no end marker at frame 1"):
        bpy.ops.videomocap.focal_from_lines()
    assert clip.tracking.camera.focal_length_pixels == focal
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_UNKNOWN_FOCAL"
    # a moving camera has its own lens
    bpy.context.scene.videomocap.camera_mode = "MOVING"
    with pytest.raises(RuntimeError, match="static camera"):
        bpy.ops.videomocap.focal_from_lines()


def test_parallel_lines_report_an_error_and_change_nothing(clip, gen):
    bpy.context.scene.frame_set(1)
    # B drawn as two edges parallel in the image: no vanishing point
    for direction, segs in (("A", _floor_edges(gen)[0]),
                            ("B", [[[0.2, 0.3], [0.6, 0.3]], [[0.2, 0.6], [0.6, 0.6]]])):
        for i, seg in enumerate(segs, start=1):
            bpy.ops.videomocap.add_line(direction=direction)
            _place(clip, f"{direction}{i}", seg)
    focal = clip.tracking.camera.focal_length_pixels
    with pytest.raises(RuntimeError, match="direction 2 are parallel in the image"):
        bpy.ops.videomocap.focal_from_lines()
    assert clip.tracking.camera.focal_length_pixels == focal
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_UNKNOWN_FOCAL"
    assert clip.videomocap.lines_focal == ""


def test_overlay_draws_each_complete_line_where_its_markers_are(clip, gen):
    """What the draw handler draws (its GPU calls run in the real Blender)."""
    from videomocap.videomocap_addon import overlay
    _mark_lines(clip, gen, n_b=1)
    scene_lines.lines_object(clip).tracks.new(name="B2.start", frame=1)   # half a line: not drawn
    edges = _floor_edges(gen)
    geometry = overlay.line_geometry(clip, 1, lambda co: (1000 * co[0], 500 * co[1]))
    assert [(d, n) for d, n, _, _ in geometry] == [("A", "A1"), ("A", "A2"), ("B", "B1")]
    for (_, _, p, q), seg in zip(geometry, [edges[0][0], edges[0][1], edges[1][0]]):
        assert p == pytest.approx((1000 * seg[0][0], 500 * seg[0][1]), abs=1e-3)
        assert q == pytest.approx((1000 * seg[1][0], 500 * seg[1][1]), abs=1e-3)


def test_edges_that_are_not_horizontal_give_no_world_up(clip, gen):
    _mark_lines(clip, gen)
    clip.videomocap.lines_horizontal = False
    assert bpy.ops.videomocap.focal_from_lines() == {'FINISHED'}
    assert not clip.videomocap.has_world_up
    camera = capture_io.camera_io.read_camera(bpy.context.scene, clip, bpy.context.scene.videomocap, 1, 5)[0]
    assert "world_up" not in camera and camera["focal_px"] > 0


def test_a_distorted_lens_is_undistorted_at_the_measured_focal_length(clip, gen):
    """Lines on footage with barrel distortion: read through the clip's lens, re-read at the
    measured focal length until it settles on the truth."""
    from videomocap.videomocap_addon import conversions as conv
    tcam = clip.tracking.camera
    tcam.distortion_model = 'POLYNOMIAL'
    tcam.k1 = -0.15
    truth = float(gen.camera.focal_px[0])
    lens = conv.lens_from_tracking_camera(tcam, h.WIDTH, h.HEIGHT)._replace(focal=truth)
    bpy.context.scene.frame_set(1)
    for direction, co in zip("AB", _floor_edges(gen)):
        for i, seg in enumerate(co, start=1):
            uv = np.stack([seg[:, 0] * h.WIDTH, (1.0 - seg[:, 1]) * h.HEIGHT], axis=-1)
            assert bpy.ops.videomocap.add_line(direction=direction) == {'FINISHED'}
            _place(clip, f"{direction}{i}", conv.capture_uv_to_markers(uv, h.WIDTH, h.HEIGHT, lens))
    assert bpy.ops.videomocap.focal_from_lines() == {'FINISHED'}
    assert tcam.focal_length_pixels == pytest.approx(truth, rel=3e-3)


def test_a_line_marked_along_the_wrong_direction_is_named_and_sets_nothing(clip, gen):
    edges_a, edges_b = _floor_edges(gen, offsets=(-0.6, -0.2, 0.2, 0.6))
    bpy.context.scene.frame_set(1)
    for i, seg in enumerate(edges_a, start=1):
        bpy.ops.videomocap.add_line(direction="A")
        _place(clip, f"A{i}", edges_b[1] if i == 3 else seg)      # A3 drawn along B
    for i, seg in enumerate(edges_b[::3], start=1):
        bpy.ops.videomocap.add_line(direction="B")
        _place(clip, f"B{i}", seg)
    focal = clip.tracking.camera.focal_length_pixels
    with pytest.raises(RuntimeError, match="focal length not set: .*A3 is [0-9.]+ px off where the others"):
        bpy.ops.videomocap.focal_from_lines()
    assert clip.tracking.camera.focal_length_pixels == focal
    assert not clip.videomocap.has_world_up and clip.videomocap.lines_focal == ""
    # put right, it measures
    _place(clip, "A3", edges_a[2])
    assert bpy.ops.videomocap.focal_from_lines() == {'FINISHED'}
    assert clip.tracking.camera.focal_length_pixels == pytest.approx(float(gen.camera.focal_px[0]), rel=2e-3)


def test_focal_from_a_35mm_equivalent_keeps_the_diagonal_angle_of_view(clip):
    """A phone's 26 mm (35 mm equivalent): the clip's focal length gives the image's
    diagonal the angle of view 26 mm gives a 36 x 24 mm frame's; Static, Known Focal
    follows; undo restores both; a solved camera refuses it with the reason."""
    import math
    h.start_undo()
    bpy.ops.ed.undo_push(message="clip loaded")
    name = clip.name
    before = clip.tracking.camera.focal_length_pixels
    assert bpy.ops.videomocap.focal_from_equivalent('EXEC_DEFAULT', True, equivalent_mm=26.0) == {'FINISHED'}
    tcam = bpy.data.movieclips[name].tracking.camera
    diag = math.hypot(h.WIDTH, h.HEIGHT)
    fov = 2 * math.atan(diag / 2 / tcam.focal_length_pixels)
    assert math.degrees(fov) == pytest.approx(math.degrees(2 * math.atan(math.hypot(36, 24) / 2 / 26.0)), abs=1e-3)
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_KNOWN"
    assert bpy.ops.ed.undo() == {'FINISHED'}
    assert bpy.data.movieclips[name].tracking.camera.focal_length_pixels == pytest.approx(before)
    assert bpy.context.scene.videomocap.camera_mode == "STATIC_UNKNOWN_FOCAL"
    bpy.context.scene.videomocap.camera_mode = "MOVING"
    assert not bpy.ops.videomocap.focal_from_equivalent.poll()
    with pytest.raises(RuntimeError, match="For a static camera"):
        bpy.ops.videomocap.focal_from_equivalent(equivalent_mm=26.0)


class _Labels:
    """A layout that records the text of its ``label`` calls (panels draw into it)."""

    def __init__(self, texts):
        self.texts = texts

    def label(self, text="", **kwargs):
        self.texts.append(text)

    def __getattr__(self, name):
        return lambda *a, **k: _Labels(self.texts)


def test_a_phone_clip_states_its_lens_in_the_panel_and_for_focal_from_equivalent(empty_scene, tmp_path):
    """An iPhone movie's stated 35 mm equivalent: the Camera panel says the solve starts from
    it (Static, Unknown Focal), and Focal Length from 35 mm Equivalent takes it From the
    Video; a movie that states none refuses From the Video with the reason."""
    import math
    from types import SimpleNamespace

    from videomocap.videomocap_addon import panels
    lm = _load.helper("lens_movie")
    clip = bpy.data.movieclips.load(str(lm.phone_movie(tmp_path / "IMG_0001.MOV", 26.0)))
    assert tuple(clip.size) == (64, 48)
    scene = bpy.context.scene
    scene.active_clip = clip
    scene.videomocap.camera_mode = "STATIC_UNKNOWN_FOCAL"
    texts = []
    panels.VIDEOMOCAP_PT_camera.draw(SimpleNamespace(layout=_Labels(texts)),
                                     SimpleNamespace(scene=scene, edit_movieclip=clip))
    assert "Video states a 26 mm lens" in texts and lm.LENS in texts and "The solve starts from it" in texts
    assert bpy.ops.videomocap.focal_from_equivalent(from_video=True) == {'FINISHED'}
    assert clip.tracking.camera.focal_length_pixels == pytest.approx(26.0 * math.hypot(64, 48) / math.hypot(36, 24))
    assert scene.videomocap.camera_mode == "STATIC_KNOWN"

    plain = bpy.data.movieclips.load(str(tmp_path / "IMG_0001_plain.mp4"))
    scene.active_clip = plain
    scene.videomocap.camera_mode = "STATIC_UNKNOWN_FOCAL"
    texts.clear()
    panels.VIDEOMOCAP_PT_camera.draw(SimpleNamespace(layout=_Labels(texts)),
                                     SimpleNamespace(scene=scene, edit_movieclip=plain))
    assert "Assumed lens: about 40 mm" in texts
    focal = plain.tracking.camera.focal_length_pixels
    with pytest.raises(RuntimeError, match="does not state a 35 mm-equivalent focal length.*by hand"):
        bpy.ops.videomocap.focal_from_equivalent(from_video=True)
    assert plain.tracking.camera.focal_length_pixels == focal
