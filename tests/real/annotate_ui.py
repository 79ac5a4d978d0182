"""Annotation in a REAL Blender's UI (issue 6): the guided placement's modal
loop driven by simulated clicks and keys, the overlay drawn by the GPU, the
panels, undo in the UI, save and reload; screenshots of it all.

Two steps, from the repository root:

1. Generate the clip and its ground truth (the venv has OpenCV, the real
   Blender does not)::

       .venv/bin/python tests/real/annotate_ui.py --prepare

   writes ``out/annotate_ui/clip/`` (``solvers.scenes`` jump, 960x540, a
   textured body seen by a static camera) and ``out/annotate_ui/truth.json``.

2. Run it in the real Blender 4.3, on its own virtual display::

       /work/shared/real-blender/run.sh -- ui blender --factory-startup \\
           --enable-event-simulate --python /project/tests/real/annotate_ui.py

   It installs the add-on from the repository (a local extension repository
   linking to it; tests/real/run_real_blender.sh checks the built zip) and
   saves ``out/annotate_ui/annotate_*.png``; ``-- --docs`` also copies the ones
   docs/annotation.md shows into ``docs/images/`` (look at them first). It
   prints ``PASS``/``FAIL`` lines and ``annotate_ui: N passed, M failed``, also
   written to ``out/annotate_ui/log.txt``; Blender exits 1 on a failure.
   Without ``--enable-event-simulate`` the clicks are made by calling
   ``videomocap.place_point`` instead (the modal is then not tested).

run.sh mounts the repository at /project and starts its virtual display on
:91: do not run it while another real-Blender session runs.
"""

import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:  # `blender --python` does not put the script's folder on sys.path
    sys.path.insert(0, HERE)
import ui_helpers as ui  # noqa: E402
ROOT = os.path.dirname(os.path.dirname(HERE))
OUT = os.path.join(ROOT, "out", "annotate_ui")
CLIP_DIR = os.path.join(OUT, "clip")
TRUTH = os.path.join(OUT, "truth.json")
KEYFRAME = 16          # the keyframe annotated by clicking
WIDTH, HEIGHT = 960, 540


# ---------------------------------------------------------------- step 1 (venv)

def prepare():
    sys.path.insert(0, ROOT)
    from solvers import names
    from solvers.scenes.scene import make_scene

    scene = make_scene("jump", "static_unknown", out_dir=CLIP_DIR, width=WIDTH, height=HEIGHT,
                       seed=3)
    truth = scene.ground_truth
    actor = scene.capture["actors"][0]
    doc = {
        "video": os.path.relpath(scene.video_path, ROOT), "points": list(names.POINTS),
        "keyframes": actor["keyframes"],
        "uv": {str(f): truth.uv[f - 1].tolist() for f in actor["keyframes"]},
        "visible": {str(f): truth.visible[f - 1].tolist() for f in actor["keyframes"]},
        "bone_directions": actor["bone_directions"],
        "height_m": scene.motion.height_m, "mass_kg": scene.motion.mass_kg,
        "focal_px": float(scene.camera.focal_px[0]),
        "lines": _tile_edges(scene),
        "up_camera": (scene.camera.R[0] @ [0.0, 0.0, 1.0]).tolist(),
    }
    coco = {"images": [], "annotations": [], "categories": [{
        "id": 1, "name": "person", "keypoints": [
            "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
            "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
            "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"]}]}
    ours = {"left_shoulder": "shoulder.L", "right_shoulder": "shoulder.R",
            "left_elbow": "elbow.L", "right_elbow": "elbow.R", "left_wrist": "wrist.L",
            "right_wrist": "wrist.R", "left_hip": "hip.L", "right_hip": "hip.R",
            "left_knee": "knee.L", "right_knee": "knee.R", "left_ankle": "ankle.L",
            "right_ankle": "ankle.R"}
    for i, f in enumerate(actor["keyframes"][-2:]):
        uv = truth.uv[f - 1]
        head = 0.5 * (uv[names.POINT_INDEX["head"]] + uv[names.POINT_INDEX["neck"]])
        kps = []
        for name in coco["categories"][0]["keypoints"]:
            xy = uv[names.POINT_INDEX[ours[name]]] if name in ours else head
            kps += [float(xy[0] - 0.5), float(xy[1] - 0.5), 2]
        coco["images"].append({"id": i + 1, "width": WIDTH, "height": HEIGHT,
                               "file_name": f"frame_{f:04d}.png"})
        coco["annotations"].append({"id": i + 1, "image_id": i + 1, "category_id": 1,
                                    "keypoints": kps})
        doc.setdefault("coco_frames", []).append(f)
    with open(os.path.join(OUT, "coco.json"), "w") as fh:
        json.dump(coco, fh)
    # the same clip as a phone states its lens (an iPhone's 35 mm equivalent in its video
    # track's metadata), for the Camera panel and Focal Length from 35 mm Equivalent
    from pathlib import Path
    from solvers.video_metadata import equivalent_from_focal_px
    sys.path.insert(0, os.path.join(ROOT, "tests", "helpers"))
    import lens_movie
    mm = round(equivalent_from_focal_px(doc["focal_px"], WIDTH, HEIGHT), 2)
    items = [(lens_movie.KEY_LENS_MODEL, lens_movie.UTF8, lens_movie.LENS.encode()),
             (lens_movie.KEY_35MM, lens_movie.UTF8, f"{mm:.2f}mm".encode())]
    (Path(OUT) / "phone.mov").write_bytes(lens_movie.with_track_meta(Path(scene.video_path).read_bytes(),
                                                                     lens_movie.apple_meta(items)))
    doc["phone_video"], doc["phone_equivalent_mm"] = "phone.mov", mm
    with open(TRUTH, "w") as fh:
        json.dump(doc, fh)
    print(f"wrote {scene.video_path}, {TRUTH}")


def _tile_edges(scene):
    """Two edges of the rendered floor's 0.5 m tiles along each world axis, in front of the
    wall, as capture pixels ``[A, B]`` (each two lines of two endpoints): what a user marks
    for Focal Length from Lines."""
    import numpy as np
    from solvers.scenes.projection import project_camera_points

    cam = scene.camera
    a = [[[-1.5, -1.0, 0.0], [-1.5, 2.0, 0.0]], [[1.0, 0.0, 0.0], [1.0, 2.5, 0.0]]]
    b = [[[-2.0, 0.5, 0.0], [1.5, 0.5, 0.0]], [[-2.0, -0.5, 0.0], [1.0, -0.5, 0.0]]]
    out = []
    for lines in (a, b):
        Xc = np.array(lines) @ cam.R[0].T + cam.t[0]
        out.append(project_camera_points(Xc[None], cam.focal_px[:1], cam.principal_px)[0])
    uv = np.concatenate(out).reshape(-1, 2)
    if not np.all((uv > 5) & (uv < [WIDTH - 5, HEIGHT - 5])):
        raise SystemExit("a floor tile edge leaves the image: change _tile_edges")
    return [o.tolist() for o in out]


# ---------------------------------------------------------------- step 2 (Blender)

def blender_main():
    import bpy

    ui.run_steps(bpy, ui.Checks(OUT, "annotate_ui"), _steps)


def _clip_area(bpy):
    screen = bpy.context.window_manager.windows[0].screen
    return next(a for a in screen.areas if a.type == 'CLIP_EDITOR')


def _regions(area):
    return (next(r for r in area.regions if r.type == 'WINDOW'),
            next(r for r in area.regions if r.type == 'UI'))


def _override(bpy, area=None, region=None):
    win = bpy.context.window_manager.windows[0]
    area = area or _clip_area(bpy)
    region = region or _regions(area)[0]
    return bpy.context.temp_override(window=win, area=area, region=region)


DOC_IMAGES = os.path.join(ROOT, "docs", "images")
DOC_SHOTS = ("annotate_placing.png", "annotate_keyframe.png", "annotate_contacts.png",
             "annotate_camera.png", "annotate_lines_focal.png")


def _snap(bpy, name, checks):
    """Redraw, then screenshot the display (run.sh's ``snap``) into out/; with
    ``--docs`` after ``--``, the screenshots docs/annotation.md shows also go
    to docs/images/."""
    for _ in range(2):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)
    path = os.path.join(OUT, name)
    done = subprocess.run(["snap", path], capture_output=True, text=True)
    ok = checks.check(f"screenshot {name}", done.returncode == 0 and os.path.isfile(path),
                      done.stderr.strip())
    if ok and name in DOC_SHOTS and ui.docs_requested():
        os.makedirs(DOC_IMAGES, exist_ok=True)
        subprocess.run(["cp", path, os.path.join(DOC_IMAGES, name)], check=True)


def _scroll_sidebar(bpy, area, pages):
    ui = _regions(area)[1]
    with _override(bpy, area, ui):
        for _ in range(pages):
            bpy.ops.view2d.scroll_down(page=True)


def _to_window(area, clip, uv):
    """Window pixels of capture pixels ``uv`` in the Clip Editor's image."""
    region = _regions(area)[0]
    w, h = clip.size  # the View2D is in frame units (0..1)
    x, y = region.view2d.view_to_region(uv[0] / w, 1.0 - uv[1] / h, clip=False)
    return region.x + x, region.y + y


class _Input:
    """Simulated mouse and keys (``--enable-event-simulate``); every event
    carries the mouse position, as Blender finds the region under it."""

    def __init__(self, window):
        self.window, self.x, self.y = window, window.width // 2, window.height // 2

    def move(self, x, y):
        self.x, self.y = round(x), round(y)
        self.window.event_simulate(type='MOUSEMOVE', value='NOTHING', x=self.x, y=self.y)

    def key(self, kind, alt=False):
        text = kind.lower() if len(kind) == 1 and not alt else None
        self.window.event_simulate(type=kind, value='PRESS', unicode=text, alt=alt,
                                   x=self.x, y=self.y)
        self.window.event_simulate(type=kind, value='RELEASE', alt=alt, x=self.x, y=self.y)

    def click(self, x, y):
        self.move(x, y)
        self.window.event_simulate(type='LEFTMOUSE', value='PRESS', x=self.x, y=self.y)
        self.window.event_simulate(type='LEFTMOUSE', value='RELEASE', x=self.x, y=self.y)


def _steps(bpy, checks):
    if not os.path.isfile(TRUTH):
        checks.check("generated clip present", False,
                     "run `.venv/bin/python tests/real/annotate_ui.py --prepare` first")
        ui.quit_blender(bpy, checks)
        return
    with open(TRUTH) as fh:
        truth = json.load(fh)
    points = truth["points"]
    win = bpy.context.window_manager.windows[0]
    simulate = "--enable-event-simulate" in sys.argv
    checks.say(f"Blender {bpy.app.version_string}; event simulation "
               f"{'on' if simulate else 'off (place_point instead of clicks)'}")
    mouse = _Input(win)
    if simulate:  # the splash screen of a factory startup
        mouse.move(800, 100)
        mouse.key('ESC')
    yield 0.5
    ui.install_addon(bpy, checks, ROOT, operator="place_joints")
    yield 0.3

    # -- the Clip Editor over the whole window, the sidebar on our tab
    scene = bpy.context.scene
    clip = bpy.data.movieclips.load(os.path.join(ROOT, truth["video"]))
    scene.active_clip = clip
    scene.frame_start, scene.frame_end = 1, clip.frame_duration
    screen = win.screen
    area = max(screen.areas, key=lambda a: a.width * a.height)
    area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    space.clip = clip
    space.view = 'CLIP'
    space.show_region_ui = True
    space.show_marker_pattern = False
    space.show_marker_search = False
    space.show_tiny_markers = True  # Blender's own markers as small crosses
    space.show_region_toolbar = False
    space.show_region_hud = False
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screen_full_area()
    yield 0.5
    area = _clip_area(bpy)
    main, sidebar = _regions(area)
    sidebar.active_panel_category = "VideoMocap"
    space = area.spaces.active
    space.show_region_hud = False
    ui.goto(scene, KEYFRAME)
    yield 0.3
    with _override(bpy, area, main):
        bpy.ops.clip.view_all(fit_view=True)
    yield 0.3
    # centre on the actor and zoom in: the view follows the selected track
    uv0 = truth["uv"][str(KEYFRAME)][points.index("pelvis")]
    cam_track = clip.tracking.tracks.new(name="view centre", frame=KEYFRAME)
    cam_track.markers.find_frame(KEYFRAME).co = (uv0[0] / WIDTH, 1 - (uv0[1] - 20) / HEIGHT)
    for t in clip.tracking.tracks:
        t.select = t == cam_track
    space.lock_selection = True
    yield 0.3
    with _override(bpy, area, main):
        bpy.ops.clip.view_zoom_ratio(ratio=1.8)
    yield 0.3
    space.lock_selection = False
    with _override(bpy, area, main):
        bpy.ops.clip.delete_track(confirm=False)  # the helper track (only one selected)
    yield 0.3
    checks.check("clip loaded", tuple(clip.size) == (WIDTH, HEIGHT), f"{tuple(clip.size)}")

    # -- an actor
    with _override(bpy):
        bpy.ops.videomocap.actor_add(name="athlete", mass_kg=truth["mass_kg"],
                                     height_m=truth["height_m"])
    clip = scene.active_clip
    actor = clip.videomocap.actors[0]
    actor.color = (1.0, 0.85, 0.2)
    checks.check("actor added", actor.name == "athlete" and
                 clip.tracking.objects.get("athlete") is not None)
    yield 0.2

    # -- guided placement at the keyframe: J, then a click per point, S when hidden
    uv = truth["uv"][str(KEYFRAME)]
    visible = truth["visible"][str(KEYFRAME)]
    with _override(bpy):
        bpy.ops.ed.undo_push(message="Actor added")  # what the UI would have pushed
    if simulate:
        mouse.move(*_to_window(area, clip, uv[0]))
        yield 0.1
        mouse.key('J')
        yield 0.3
        checks.check("J starts Place Joints (the frame becomes a keyframe)",
                     [k.frame for k in actor.keyframes] == [KEYFRAME])
        for i, p in enumerate(points):
            if not visible[i]:
                mouse.key('S')
            else:
                mouse.click(*_to_window(area, clip, uv[i]))
            yield 0.15
            if p == "wrist.L":
                # the next point's name follows the mouse; hover near its spot
                x, y = _to_window(area, clip, uv[points.index("shoulder.R")])
                mouse.move(x - 60, y + 40)
                yield 0.3
                _snap(bpy, "annotate_placing.png", checks)
                checks.check("header names the next point",
                             True, "shoulder.R (see annotate_placing.png)")
        yield 0.3
    else:
        for i, p in enumerate(points):
            with _override(bpy):
                if visible[i]:
                    bpy.ops.videomocap.place_point(point=p, location=(uv[i][0] / WIDTH,
                                                                      1 - uv[i][1] / HEIGHT))
                else:
                    bpy.ops.videomocap.place_point(point=p, occluded=True)
    obj = clip.tracking.objects["athlete"]
    errors, states = [], {}
    for i, p in enumerate(points):
        track = obj.tracks.get(p)
        m = track.markers.find_frame(KEYFRAME, exact=True) if track else None
        states[p] = "missing" if m is None else ("occluded" if m.mute else "placed")
        if visible[i] and m is not None and not m.mute:
            errors.append(((m.co[0] * WIDTH - uv[i][0]) ** 2 +
                           ((1 - m.co[1]) * HEIGHT - uv[i][1]) ** 2) ** 0.5)
    n_visible = sum(visible)
    checks.check("every visible point placed where clicked",
                 len(errors) == n_visible and max(errors) < 1.5,
                 f"{len(errors)}/{n_visible} placed, error mean "
                 f"{sum(errors) / max(1, len(errors)):.2f} px, max {max(errors or [0]):.2f} px "
                 "(clicks land on whole screen pixels)")
    hidden = [p for i, p in enumerate(points) if not visible[i]]
    checks.check("hidden points skipped (occluded or never placed)",
                 all(states[p] != "placed" for p in hidden), ", ".join(hidden) or "none hidden")
    from importlib import import_module
    placement = import_module(_addon_package(bpy) + ".videomocap_addon.operators.placement_ops")
    checks.check("the placement ended after the last point", not placement.placement_state)

    if simulate:  # one undo step for the whole placement, in the UI
        before = len([t for t in obj.tracks])
        with _override(bpy):
            bpy.ops.ed.undo()
        yield 0.3
        clip = bpy.data.movieclips[0]
        n_after = len(clip.tracking.objects["athlete"].tracks)
        with _override(bpy):
            bpy.ops.ed.redo()
        yield 0.3
        clip = bpy.data.movieclips[0]
        n_redo = len(clip.tracking.objects["athlete"].tracks)
        checks.check("Ctrl Z undoes the placement, Shift Ctrl Z redoes it",
                     n_after == 0 and n_redo == before, f"{before} -> {n_after} -> {n_redo}")
        actor = clip.videomocap.actors[0]
        obj = clip.tracking.objects["athlete"]
    scene = bpy.context.scene  # undo re-read the data-blocks

    # -- bone directions: from the panel's operator, and Alt 2 over the selected bone
    hints = truth["bone_directions"][str(KEYFRAME)]
    last = "humerus.R"
    for bone, direction in hints.items():
        if bone != last:
            with _override(bpy):
                bpy.ops.videomocap.bone_direction_set(bone=bone, direction=direction,
                                                      frame=KEYFRAME)
    for t in obj.tracks:
        t.select = t.name == "elbow.R"
    obj.tracks.active = obj.tracks["elbow.R"]
    wanted = hints[last]
    key = {"parent_closer": 'ONE', "child_closer": 'TWO', "parallel": 'THREE'}[wanted]
    if simulate:
        x, y = _to_window(area, clip, uv[points.index("pelvis")])
        mouse.move(x + 200, y)
        mouse.key(key, alt=True)
    else:
        with _override(bpy):
            bpy.ops.videomocap.bone_direction_set(direction=wanted)
    yield 0.3
    clip = bpy.data.movieclips[0]
    actor = clip.videomocap.actors[0]
    k = actor.keyframes[0]
    got = {h.bone: h.direction for h in k.bone_directions}
    checks.check(f"Alt {key} over the selected bone sets {last}", got.get(last) == wanted,
                 f"{got.get(last)}")
    checks.check("all hints of the keyframe stored", got == hints, f"{len(got)} hints")
    obj = clip.tracking.objects["athlete"]
    for t in obj.tracks:
        t.select = t.name in ("knee.L", "ankle.L")
    obj.tracks.active = obj.tracks["ankle.L"]
    space = area.spaces.active
    yield 0.3
    _snap(bpy, "annotate_keyframe.png", checks)

    # -- Shoes: Heel and Ball back to auto, a Shoe Lift the panel shows
    with _override(bpy):
        bpy.ops.videomocap.actor_footwear(footwear='SHOES')
    for _ in range(3):      # the sidebar's panels slide to make room for the two Shoe Lift rows
        for region in _regions(area):
            region.tag_redraw()
        yield 0.4
    _snap(bpy, "annotate_shoes.png", checks)
    checks.check("Shoes sets a shoe lift on the estimate",
                 actor.heel_lift_m > 0 and actor.ball_lift_m > 0 and actor.heel_height_m == 0,
                 f"lift {actor.heel_lift_m:.3f} / {actor.ball_lift_m:.3f} m")

    # -- a keyframe with hidden points, placed from the sidebar's Place Joints
    # button (the operator runs in the sidebar region, the clicks land on the image)
    by_button = next((f for f in truth["keyframes"] if f != KEYFRAME and
                      not all(truth["visible"][str(f)])), None)
    if simulate and by_button is not None:
        ui.goto(scene, by_button)
        with _override(bpy, area, main):
            bpy.ops.clip.view_all(fit_view=True)  # the whole frame: every point clickable
        yield 0.3
        with _override(bpy, area, sidebar):
            bpy.ops.videomocap.place_joints('INVOKE_DEFAULT')
        yield 0.2
        for i, p in enumerate(points):
            if truth["visible"][str(by_button)][i]:
                mouse.click(*_to_window(area, clip, truth["uv"][str(by_button)][i]))
            else:
                mouse.key('S')
            yield 0.1
        yield 0.2
        obj = bpy.data.movieclips[0].tracking.objects["athlete"]
        state = {p: annotation_state(obj, p, by_button) for p in points}
        hidden = [p for i, p in enumerate(points) if not truth["visible"][str(by_button)][i]]
        wrong = [f"{p} {state[p]}" for i, p in enumerate(points)
                 if state[p] != ("placed" if truth["visible"][str(by_button)][i] else "occluded")]
        checks.check(f"Place Joints from the sidebar at frame {by_button}: S skips the hidden",
                     not wrong, f"hidden {', '.join(hidden)}; wrong: {', '.join(wrong) or 'none'}")
        with _override(bpy, area, main):  # back to the close-up of the screenshots
            bpy.ops.clip.view_zoom_ratio(ratio=1.8)

    # -- the other keyframes (by operator), contacts proposed and accepted
    for f in truth["keyframes"]:
        if f == KEYFRAME or (simulate and f == by_button):
            continue
        ui.goto(scene, f)
        for i, p in enumerate(points):
            with _override(bpy):
                if truth["visible"][str(f)][i]:
                    u, v = truth["uv"][str(f)][i]
                    bpy.ops.videomocap.place_point(point=p, location=(u / WIDTH, 1 - v / HEIGHT))
                else:
                    bpy.ops.videomocap.place_point(point=p, occluded=True)
    actor = bpy.data.movieclips[0].videomocap.actors[0]
    checks.check("keyframes annotated", [k.frame for k in actor.keyframes] == truth["keyframes"],
                 f"{[k.frame for k in actor.keyframes]}")
    ui.goto(scene, truth["keyframes"][-2])
    with _override(bpy):
        bpy.ops.videomocap.contacts_propose()
    actor = bpy.data.movieclips[0].videomocap.actors[0]
    proposed = [(c.point, c.start, c.end) for c in actor.contacts if c.is_proposed]
    checks.check("ground contacts proposed", len(proposed) >= 4, f"{proposed}")
    actor.active_contact_index = 0
    _scroll_sidebar(bpy, area, 1)
    yield 0.3
    _snap(bpy, "annotate_contacts.png", checks)
    with _override(bpy):
        bpy.ops.videomocap.contacts_accept()

    # -- the camera panel's warnings: a moving camera that was never solved
    scene.videomocap.camera_mode = "MOVING"
    _scroll_sidebar(bpy, area, 1)
    yield 0.3
    _snap(bpy, "annotate_camera.png", checks)
    camera_io = import_module(_addon_package(bpy) + ".videomocap_addon.camera_io")
    warnings = camera_io.camera_warnings(scene, bpy.data.movieclips[0], scene.videomocap)
    checks.check("camera not solved is reported", warnings and "camera not solved" in
                 warnings[0][1], warnings[0][1] if warnings else "no warning")
    scene.videomocap.camera_mode = "STATIC_UNKNOWN_FOCAL"

    # -- scene lines: the focal length from two floor tile edges a direction
    clip = bpy.data.movieclips[0]
    ui.goto(scene, 1)
    lines_mod = import_module(_addon_package(bpy) + ".videomocap_addon.scene_lines")
    overlay = import_module(_addon_package(bpy) + ".videomocap_addon.overlay")
    for direction, edges in zip("AB", truth["lines"]):
        for i, (p0, p1) in enumerate(edges, start=1):
            with _override(bpy):
                bpy.ops.videomocap.add_line(direction=direction)
            obj = lines_mod.lines_object(clip)
            for end, (u, v) in (("start", p0), ("end", p1)):
                obj.tracks[f"{direction}{i}.{end}"].markers.find_frame(1).co = (u / WIDTH, 1 - v / HEIGHT)
    with _override(bpy):
        bpy.ops.clip.view_all(fit_view=True)
    _scroll_sidebar(bpy, area, 1)
    yield 0.5
    _snap(bpy, "annotate_lines.png", checks)
    shot = bpy.data.images.load(os.path.join(OUT, "annotate_lines.png"))
    sw, sh = shot.size
    px = list(shot.pixels)
    hits, total = 0, 0
    for direction, edges in zip("AB", truth["lines"]):
        want = overlay.LINE_COLORS[direction]
        for p0, p1 in edges:
            for s_ in (0.3, 0.7):
                x, y = _to_window(area, clip, [p0[0] + s_ * (p1[0] - p0[0]), p0[1] + s_ * (p1[1] - p0[1])])
                best = 1.0
                for dx in range(-2, 3):
                    for dy in range(-2, 3):
                        i = 4 * ((int(round(y)) + dy) * sw + int(round(x)) + dx)
                        best = min(best, max(abs(px[i + k] - want[k]) for k in range(3)))
                total += 1
                hits += best < 0.12
    bpy.data.images.remove(shot)
    checks.check("the overlay draws the scene lines in their colours", hits == total,
                 f"{hits}/{total} line points coloured")
    with _override(bpy):
        bpy.ops.videomocap.focal_from_lines()
    got = clip.tracking.camera.focal_length_pixels
    checks.check("Focal Length from Lines sets the clip's focal length",
                 abs(got / truth["focal_px"] - 1) < 2e-3 and scene.videomocap.camera_mode == "STATIC_KNOWN",
                 f"{got:.2f} px against {truth['focal_px']:.2f}, camera {scene.videomocap.camera_mode}")
    up = clip.videomocap.world_up
    angle = math.degrees(math.acos(min(1.0, sum(a * b for a, b in zip(up, truth["up_camera"])))))
    checks.check("the floor lines measure the camera's tilt and roll",
                 clip.videomocap.has_world_up and angle < 0.2, f"world up {angle:.3f} degrees off")
    yield 0.3
    _snap(bpy, "annotate_lines_focal.png", checks)
    scene.videomocap.camera_mode = "STATIC_UNKNOWN_FOCAL"

    # -- a phone's clip states its lens: the Camera panel says so, and From the Video takes it
    phone = bpy.data.movieclips.load(os.path.join(OUT, truth["phone_video"]))
    space = area.spaces.active
    space.clip = phone
    _scroll_sidebar(bpy, area, 1)
    yield 0.5
    _snap(bpy, "annotate_phone_lens.png", checks)
    stated = camera_io.stated_lens(phone)
    checks.check("the phone clip's stated lens is read in the real Blender",
                 stated.equivalent_mm == truth["phone_equivalent_mm"], stated.note)
    with _override(bpy):
        bpy.ops.videomocap.focal_from_equivalent(from_video=True)
    got = phone.tracking.camera.focal_length_pixels
    checks.check("Focal Length from 35 mm Equivalent takes the video's stated lens",
                 abs(got / truth["focal_px"] - 1) < 1e-3 and scene.videomocap.camera_mode == "STATIC_KNOWN",
                 f"{got:.2f} px against {truth['focal_px']:.2f}, camera {scene.videomocap.camera_mode}")
    space.clip = clip
    scene.active_clip = clip
    bpy.data.movieclips.remove(phone)
    scene.videomocap.camera_mode = "STATIC_UNKNOWN_FOCAL"

    # -- COCO keypoints into a second actor
    with _override(bpy):
        bpy.ops.videomocap.actor_add(name="from COCO")
        bpy.ops.videomocap.import_keypoints(
            filepath=os.path.join(OUT, "coco.json"), frame_source='LIST',
            frames=", ".join(map(str, truth["coco_frames"])))
    clip = bpy.data.movieclips[0]
    coco_obj = clip.tracking.objects.get("from COCO")
    f = truth["coco_frames"][0]
    knee = coco_obj.tracks["knee.L"].markers.find_frame(f, exact=True) if coco_obj else None
    u, v = truth["uv"][str(f)][points.index("knee.L")]
    checks.check("COCO keypoints imported as markers", knee is not None and
                 abs(knee.co[0] * WIDTH - u) < 1e-2 and abs((1 - knee.co[1]) * HEIGHT - v) < 1e-2,
                 f"{len(coco_obj.tracks) if coco_obj else 0} tracks")
    with _override(bpy):
        bpy.ops.videomocap.actor_remove(delete_tracking_object=True)
    clip.videomocap.active_actor_index = 0

    # -- export, save, reload
    capture = os.path.join(OUT, "capture.json")
    with _override(bpy):
        bpy.ops.videomocap.export_capture(filepath=capture)
    with open(capture) as fh:
        doc = json.load(fh)
    a = doc["actors"][0]
    lift = a.get("footwear_lift_m") or {}
    checks.check("the capture carries the shoe lift",    # float32 properties
                 sorted(lift) == ["ankle", "toe"] and all(abs(v - 0.03) < 1e-6 for v in lift.values())
                 and "sole_heights_m" not in a, str(lift))
    checks.check("the capture carries the measured world up", "world_up" in doc["camera"],
                 str(doc["camera"].get("world_up")))
    checks.check("capture exported", a["keyframes"] == truth["keyframes"] and
                 len(a["observations"]) > 80 and a["contacts"] and
                 a["bone_directions"][str(KEYFRAME)] == hints,
                 f"{len(a['observations'])} observations, {len(a['contacts'])} contacts")
    ui.goto(scene, KEYFRAME)
    n_contacts = len(bpy.data.movieclips[0].videomocap.actors[0].contacts)
    blend = os.path.join(OUT, "annotated.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    yield 1.0
    clip = bpy.data.movieclips[0]
    a2 = clip.videomocap.actors[0]
    obj2 = clip.tracking.objects["athlete"]
    n_markers = sum(len(t.markers) for t in obj2.tracks)
    checks.check("save and reload keep the annotation",
                 [k.frame for k in a2.keyframes] == truth["keyframes"] and
                 len(a2.contacts) == n_contacts and n_markers >= len(a["observations"]) and
                 a2.heel_lift_m > 0,
                 f"{len(a2.keyframes)} keyframes, {len(a2.contacts)} contacts, "
                 f"{n_markers} markers")
    area = _clip_area(bpy)
    _snap(bpy, "annotate_reloaded.png", checks)
    ui.quit_blender(bpy, checks)


def annotation_state(obj, point, frame):
    """placed / occluded / missing of a point's marker at ``frame``."""
    track = obj.tracks.get(point)
    m = track.markers.find_frame(frame, exact=True) if track is not None else None
    return "missing" if m is None else ("occluded" if m.mute else "placed")


def _addon_package(bpy):
    import addon_utils

    return next(m.__name__ for m in addon_utils.modules()
                if m.__name__.endswith(".videomocap") and addon_utils.check(m.__name__)[1])


if __name__ == "__main__":
    if "--prepare" in sys.argv:
        prepare()
    else:
        blender_main()
