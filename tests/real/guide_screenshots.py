"""Screenshots of docs/user-guide.md, taken in a REAL Blender 4.3's UI from a REAL solved result.

One command, from the repository root, as root (the real Blender runs in a chroot)::

    .venv/bin/python tests/real/guide_screenshots.py --docs

It runs, in this order:

1. ``tools/demo.py`` (what ``make demo`` runs): the generated standing jump (a static
   camera of unknown focal length), its video, and the real solver chain through
   ``python -m solvers``: 2D tracking, key poses, physics interpolation. It writes
   ``out/demo_scene/video.mp4``, ``tracked.json`` (annotation and tracks) and
   ``result.json`` (every frame, joint torques, contact forces). ``--skip-demo``
   reuses them.
2. ``tools/build.py --platform linux-x64`` (``make build PLATFORM=linux-x64``) when a
   file of the add-on or the solvers is newer than ``dist/videomocap-<v>-linux_x64.zip``.
3. In the real Blender of ``/work/shared/real-blender`` (``REAL_BLENDER_RUN`` names
   another ``run.sh``), in a fresh user folder ``out/guide/blender-user``:
   ``blender --command extension install-file -r user_default -e <zip>`` (the
   zip installed as a user installs it, with its wheels), then this script inside
   ``blender --factory-startup`` on run.sh's virtual display (1600x900).

Inside Blender, driving the UI with the add-on's operators: the demo's video is
opened as a clip and its capture imported; **Key Poses** is run from the Solve
panel (modal job, progress bar); then the demo's full result is imported with
File > Import > VideoMocap Result (``out/demo_scene/result.json``, so the review
of an imported result is shown); Jump to Worst Frame; the 3D viewport at a
frame of ground contact with the force arrows; a capsule character built from
the armature's rest pose and bound with automatic weights, at three frames;
the knee and hip torques in the Graph Editor; last, without a screenshot, the
same result imported while no clip is active is scored by the Clip Editor's
overlay once it shows the clip. Screenshots go to
``out/guide/guide_*.png``; with ``--docs``, when every check passed, the command
copies the guide's six into ``docs/images/`` (look at them). PASS/FAIL lines and a
summary go to stdout and ``out/guide/log.txt``; the exit status is 1 when a check
failed.

run.sh mounts the repository at /project and starts its display on :91: only one
real-Blender session may run at a time.
"""

import json
import math
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:  # `blender --python` does not put the script's folder on sys.path
    sys.path.insert(0, HERE)
import ui_helpers as ui  # noqa: E402
ROOT = os.path.dirname(os.path.dirname(HERE))
OUT = os.path.join(ROOT, "out", "guide")
DEMO_DIR = os.path.join(ROOT, "out", "demo_scene")
DEMO_VIDEO = os.path.join(DEMO_DIR, "video.mp4")
DEMO_TRACKED = os.path.join(DEMO_DIR, "tracked.json")
DEMO_RESULT = os.path.join(DEMO_DIR, "result.json")
DOC_IMAGES = os.path.join(ROOT, "docs", "images")
ACTOR = "athlete"
PKG = "bl_ext.user_default.videomocap"
USER_FOLDER = "out/guide/blender-user"     # relative to the repository (/project inside)
VIEW_FRAME = 28          # bottom of the crouch: both feet on the ground, pushing
CHARACTER_FRAMES = (28, 33, 40)   # crouch, take-off, flight
GRAPH_FRAME = 33
DOC_SHOTS = ("guide_solving.png", "guide_panel.png", "guide_review.png", "guide_viewport.png",
             "guide_character.png", "guide_graph.png")


# ---------------------------------------------------------------- the one command (venv)

def _say(text):
    print(f"guide_screenshots: {text}", flush=True)


def _zip_path():
    version = None
    with open(os.path.join(ROOT, "blender_manifest.toml")) as fh:
        for line in fh:
            if line.strip().startswith("version"):
                version = line.split("=", 1)[1].strip().strip('"')
                break
    return os.path.join("dist", f"videomocap-{version}-linux_x64.zip")


def _newest_source():
    newest = 0.0
    for top in ("videomocap_addon", "solvers", "__init__.py", "blender_manifest.toml"):
        path = os.path.join(ROOT, top)
        if os.path.isfile(path):
            newest = max(newest, os.path.getmtime(path))
            continue
        for folder, dirs, files in os.walk(path):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            for f in files:
                newest = max(newest, os.path.getmtime(os.path.join(folder, f)))
    return newest


def _runner():
    candidates = [os.environ.get("REAL_BLENDER_RUN", ""),
                  os.path.join(ROOT, "..", "shared", "real-blender", "run.sh"),
                  "/work/shared/real-blender/run.sh"]
    return next((c for c in candidates if c and os.path.isfile(c)), None)


def orchestrate(argv):
    """Steps 1-3 of the module docstring; returns the exit status."""
    python = sys.executable
    if "--skip-demo" not in argv or not all(os.path.isfile(p) for p in
                                           (DEMO_VIDEO, DEMO_TRACKED, DEMO_RESULT)):
        _say("1. tools/demo.py (the generated jump, tracking, key poses, interpolation)")
        done = subprocess.run([python, os.path.join(ROOT, "tools", "demo.py")], cwd=ROOT)
        if done.returncode != 0:
            _say("FAIL: tools/demo.py failed (see above); nothing was captured")
            return 1
    with open(DEMO_RESULT) as fh:
        result = json.load(fh)
    n = len(result["actors"][0]["frames"])
    if not result["actors"][0].get("contact_forces"):
        _say(f"FAIL: {DEMO_RESULT} has no contact forces ({n} frames): the physics "
             "interpolation stage did not run")
        return 1
    zip_rel = _zip_path()
    zip_abs = os.path.join(ROOT, zip_rel)
    if not os.path.isfile(zip_abs) or os.path.getmtime(zip_abs) < _newest_source():
        _say(f"2. tools/build.py --platform linux-x64 -> {zip_rel}")
        done = subprocess.run([python, os.path.join(ROOT, "tools", "build.py"),
                               "--platform", "linux-x64"], cwd=ROOT)
        if done.returncode != 0:
            _say("FAIL: the build failed (see above)")
            return 1
    else:
        _say(f"2. {zip_rel} is newer than the sources: not rebuilt")
    runner = _runner()
    if runner is None:
        _say("FAIL: real-blender/run.sh not found (set REAL_BLENDER_RUN)")
        return 1
    if os.geteuid() != 0:
        _say("FAIL: the real Blender runs in a chroot: run this as root")
        return 1
    shutil.rmtree(os.path.join(ROOT, USER_FOLDER), ignore_errors=True)
    os.makedirs(OUT, exist_ok=True)
    inner = (f"export BLENDER_USER_RESOURCES=/project/{USER_FOLDER}; "
             f"blender --command extension install-file -r user_default -e /project/{zip_rel} "
             f">/project/{USER_FOLDER}-install.log 2>&1 || {{ echo 'FAIL: extension "
             f"install-file (log: {USER_FOLDER}-install.log)'; exit 1; }}; "
             "ui blender --factory-startup --enable-event-simulate "
             "--python /project/tests/real/guide_screenshots.py")
    _say(f"3. the real Blender ({runner}): install {zip_rel}, then the screenshots")
    done = subprocess.run(["bash", runner, "--", "bash", "-c", inner], cwd=ROOT)
    shutil.rmtree(os.path.join(ROOT, USER_FOLDER), ignore_errors=True)
    copied = done.returncode == 0 and "--docs" in argv
    if copied:  # only a run with every check passed replaces the guide's images
        for name in DOC_SHOTS:
            shutil.copy(os.path.join(OUT, name), os.path.join(DOC_IMAGES, name))
    _say(f"done, exit status {done.returncode}; screenshots in out/guide/"
         + (", copied to docs/images/" if copied else ""))
    return done.returncode


# ---------------------------------------------------------------- inside the real Blender

def blender_main():
    import bpy

    ui.run_steps(bpy, ui.Checks(OUT, "guide_screenshots"), _steps)


def _window(bpy):
    return bpy.context.window_manager.windows[0]


def _big_area(bpy):
    return max(_window(bpy).screen.areas, key=lambda a: a.width * a.height)


def _region(area, kind='WINDOW'):
    return next(r for r in area.regions if r.type == kind)


def _override(bpy, area, kind='WINDOW'):
    return bpy.context.temp_override(window=_window(bpy), area=area, region=_region(area, kind))


def _snap(bpy, name, checks, crop=None):
    """Redraw, screenshot the display into out/guide/ (cropped to ``crop``,
    ImageMagick geometry)."""
    for _ in range(3):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)
    path = os.path.join(OUT, name)
    done = subprocess.run(["snap", path], capture_output=True, text=True)
    if done.returncode == 0 and crop:
        done = subprocess.run(["convert", path, "-crop", crop, "+repage", path],
                              capture_output=True, text=True)
    if done.returncode == 0 and os.path.getsize(path) > 290_000:  # docs stay small
        done = subprocess.run(["convert", path, "-colors", "256", path],
                              capture_output=True, text=True)
    checks.check(f"screenshot {name}", done.returncode == 0 and os.path.isfile(path),
                 done.stderr.strip())
    return path


def _fcurves(obj):
    action = obj.animation_data.action
    if hasattr(action, "fcurves") and len(getattr(action, "layers", ())) == 0:
        return list(action.fcurves)
    from bpy_extras import anim_utils
    bag = anim_utils.action_get_channelbag_for_slot(action, obj.animation_data.action_slot)
    return list(bag.fcurves) if bag else []


def _capsule_character(bpy, arm):
    """A quick 'character': one closed capsule around each bone (a sphere split at
    its equator and stretched along the bone, its sides cut into rings every 4 cm
    so that automatic weights can bend it) and a ball for the head; one mesh in
    the armature's space, built at the rest pose."""
    import bmesh
    from mathutils import Matrix, Vector

    # thin enough that the hanging arms do not touch the thighs at rest
    radius = {"pelvis": 0.06, "back": 0.105, "neck": 0.045, "clavicle": 0.04, "humerus": 0.036,
              "radius": 0.03, "femur": 0.052, "tibia": 0.045, "metatarsal": 0.035}
    bm = bmesh.new()
    for bone in arm.data.bones:
        base = bone.name.split(".")[0]
        r = radius.get(base, 0.05)
        head, tail = Vector(bone.head_local), Vector(bone.tail_local)
        axis = tail - head
        length = axis.length
        if length < 1e-4:
            continue
        if base == "head":
            bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=10, radius=0.5 * length + 0.02,
                                      matrix=Matrix.Translation((head + tail) / 2))
            continue
        rot = axis.to_track_quat('Z', 'Y').to_matrix().to_4x4()
        made = bmesh.ops.create_uvsphere(bm, u_segments=14, v_segments=10, radius=r,
                                         matrix=Matrix.Translation(head) @ rot)
        own = set(made["verts"])
        direction = axis / length
        for v in own:
            if (v.co - head).dot(direction) > 1e-6:
                v.co += axis
        along = [e for e in bm.edges if e.verts[0] in own and e.verts[1] in own
                 and e.calc_length() > 0.5 * length]
        bmesh.ops.subdivide_edges(bm, edges=along, cuts=max(2, int(length / 0.04)),
                                  use_grid_fill=True)
    mesh = bpy.data.meshes.new("Character")
    bm.to_mesh(mesh)
    bm.free()
    for p in mesh.polygons:
        p.use_smooth = True
    obj = bpy.data.objects.new("Character", mesh)
    obj.matrix_world = arm.matrix_world.copy()
    obj.color = (0.85, 0.62, 0.45, 1.0)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _weights_follow_bones(arm, body):
    """Fraction of the vertices whose largest weight is on the bone nearest to
    them at rest, or on a bone meeting that one at a joint."""
    from mathutils.geometry import intersect_point_line
    group = {g.index: g.name for g in body.vertex_groups}
    ends = {b.name: (b.head_local.copy(), b.tail_local.copy()) for b in arm.data.bones}
    near = {a: {b for b, eb in ends.items() if min((p - q).length for p in ea for q in eb) < 0.01}
            for a, ea in ends.items()}

    def distance(co, seg):
        closest, t = intersect_point_line(co, *seg)
        if t < 0:
            closest = seg[0]
        elif t > 1:
            closest = seg[1]
        return (co - closest).length

    good = 0
    for v in body.data.vertices:
        nearest = min(ends, key=lambda n: distance(v.co, ends[n]))
        best = max(v.groups, key=lambda g: g.weight, default=None)
        if best is not None and group.get(best.group) in near[nearest]:
            good += 1
    return good / max(len(body.data.vertices), 1)


def _pose_points(bpy, arm, empties=()):
    """World positions of the bones' ends at the current frame, and of the tips of
    the visible force arrows."""
    from mathutils import Vector
    pts = []
    for pb in arm.pose.bones:
        pts += [arm.matrix_world @ pb.head, arm.matrix_world @ pb.tail]
    for e in empties:
        if not e.hide_viewport and e.scale.z > 1e-3:
            pts += [e.matrix_world.translation.copy(),
                    e.matrix_world @ Vector((0.0, 0.0, e.empty_display_size))]
    return pts


def _frame_on(space, area, pts, yaw_deg, pitch_deg=78.0, fill=0.82):
    """Look at the points from ``yaw_deg`` (azimuth) so they fill ``fill`` of the view."""
    from mathutils import Euler, Vector
    r3d = space.region_3d
    r3d.view_perspective = 'PERSP'
    rot = Euler((math.radians(pitch_deg), 0.0, math.radians(yaw_deg)), 'XYZ').to_quaternion()
    r3d.view_rotation = rot
    lo = Vector([min(p[k] for p in pts) for k in range(3)])
    hi = Vector([max(p[k] for p in pts) for k in range(3)])
    centre = (lo + hi) / 2
    r3d.view_location = centre
    # extent of the points across the view (its x and y axes)
    inv = rot.to_matrix().transposed()
    local = [inv @ (p - centre) for p in pts]
    half_w = max(abs(v.x) for v in local)
    half_h = max(abs(v.y) for v in local)
    region = _region(area)
    aspect = region.width / max(region.height, 1)
    # the viewport's lens: 2 * 36 mm sensor across the longer side
    tan_half = 36.0 / space.lens
    half_view_w = half_w / fill
    half_view_h = half_h / fill
    need_w = half_view_w / tan_half if aspect >= 1 else half_view_w / (tan_half * aspect)
    need_h = half_view_h / (tan_half / aspect) if aspect >= 1 else half_view_h / tan_half
    depth = max(abs(v.z) for v in local)
    r3d.view_distance = max(need_w, need_h) + depth


def _facing_yaw(arm):
    """Azimuth (degrees) of the actor's facing at the current frame, from its hips."""
    hip_l = arm.matrix_world @ arm.pose.bones["femur.L"].head
    hip_r = arm.matrix_world @ arm.pose.bones["femur.R"].head
    lateral = hip_l - hip_r
    forward = (lateral.y, -lateral.x)   # lateral x up (Z), in the ground plane
    return math.degrees(math.atan2(forward[1], forward[0]))


def _view_yaw(facing_deg, from_side_deg):
    """View yaw that looks at an actor facing ``facing_deg`` from ``from_side_deg``
    off its front (Blender's view yaw 0 looks along +Y)."""
    seen_from = math.radians(facing_deg + from_side_deg)   # where the eye is, from the actor
    direction = (-math.cos(seen_from), -math.sin(seen_from))   # eye -> actor
    return math.degrees(math.atan2(-direction[0], direction[1]))


def _steps(bpy, checks):
    missing = [p for p in (DEMO_VIDEO, DEMO_TRACKED, DEMO_RESULT) if not os.path.isfile(p)]
    if missing:
        checks.check("inputs present", False, f"missing {', '.join(missing)}: run "
                     "`.venv/bin/python tests/real/guide_screenshots.py` (it runs tools/demo.py)")
        ui.quit_blender(bpy, checks)
        return
    win = _window(bpy)
    checks.say(f"Blender {bpy.app.version_string}")
    if "--enable-event-simulate" in sys.argv:  # the splash screen of a factory startup
        win.event_simulate(type='MOUSEMOVE', value='NOTHING', x=800, y=100)
        win.event_simulate(type='ESC', value='PRESS', x=800, y=100)
        win.event_simulate(type='ESC', value='RELEASE', x=800, y=100)
    yield 0.5
    if ui.enable_installed(bpy, checks, PKG) is None:
        ui.quit_blender(bpy, checks)
        return
    yield 0.3
    from importlib import import_module
    jobs = import_module(PKG + ".videomocap_addon.jobs")
    solve_apply = import_module(PKG + ".videomocap_addon.solve_apply")
    overlay_review = import_module(PKG + ".videomocap_addon.overlay_review")
    # out/demo.blend is saved by the bpy 5.0 module, which Blender 4.3 cannot
    # read: build the same scene from the demo's files, as demo.py does
    scene = bpy.context.scene
    for name in ("Cube", "Light", "Camera"):  # the factory startup's objects
        if name in bpy.data.objects:
            bpy.data.objects.remove(bpy.data.objects[name])
    clip = bpy.data.movieclips.load(DEMO_VIDEO)
    scene.active_clip = clip
    scene.frame_start = clip.frame_start
    scene.frame_end = clip.frame_start + clip.frame_duration - 1
    area = _big_area(bpy)
    area.type = 'CLIP_EDITOR'
    area.spaces.active.clip = clip
    with _override(bpy, area):
        ok_cap = bpy.ops.videomocap.import_capture(filepath=DEMO_TRACKED)
    checks.check("demo capture (annotation and tracks) imported",
                 ok_cap == {'FINISHED'} and len(clip.videomocap.actors) == 1, clip.name)
    yield 0.3

    # -- 1. the Clip Editor over the whole window, the sidebar on our tab
    area = _big_area(bpy)
    area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    space.clip = clip
    space.view = 'CLIP'
    space.show_region_ui = True
    space.show_region_toolbar = False
    space.show_marker_pattern = False
    space.show_marker_search = False
    space.show_tiny_markers = True
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screen_full_area()
    yield 0.5
    area = _big_area(bpy)
    _region(area, 'UI').active_panel_category = "VideoMocap"
    space = area.spaces.active
    space.show_track_path = False
    scene.videomocap_solve.show_review = True
    scene.videomocap_solve.show_error_lines = True
    ui.goto(scene, 45)
    with _override(bpy, area):
        bpy.ops.clip.view_all(fit_view=True)
    yield 0.5
    with _override(bpy, area, 'UI'):
        for _ in range(12):
            bpy.ops.view2d.scroll_down(page=True)
    yield 0.5

    # -- Key Poses from the panel, as a user presses it: modal, progress, result
    with _override(bpy, area):
        started = bpy.ops.videomocap.solve_key_poses('INVOKE_DEFAULT')
    checks.check("Key Poses runs modal", started == {'RUNNING_MODAL'}, str(started))
    yield 0.8
    _snap(bpy, "guide_solving.png", checks)
    for _ in range(240):
        job = jobs.active_job()
        if job is None or job.finished:
            break
        yield 0.5
    yield 1.0
    outcome = dict(jobs.last_outcome or {})
    rev = solve_apply.review(solve_apply.result_armature(ACTOR))
    checks.check("Key Poses solved in this Blender", rev is not None,
                 f"{outcome.get('state')}: {outcome.get('text')}")
    ui.goto(scene, 45)
    yield 1.5
    _snap(bpy, "guide_panel.png", checks)

    # -- 2. the demo's full solved result, imported from its file (File > Import)
    with _override(bpy, area):
        imported = bpy.ops.videomocap.import_result(filepath=DEMO_RESULT)
    arm = solve_apply.result_armature(ACTOR)
    empties = [o for o in bpy.data.objects if o.type == 'EMPTY' and
               o.get("videomocap_actor") == ACTOR]
    with open(DEMO_RESULT) as fh:
        doc = json.load(fh)
    n_frames = len(doc["actors"][0]["frames"])
    rev = solve_apply.review(arm)
    checks.check("the full result imported (File > Import > VideoMocap Result)",
                 imported == {'FINISHED'} and arm is not None and len(empties) == 4
                 and rev is not None and len(rev.frames) == n_frames,
                 f"{arm.name if arm else None}: {n_frames} frames, {len(empties)} force arrows")
    summary = rev.summary() if rev is not None else None
    solver_px = doc["actors"][0].get("diagnostics", {}).get("reprojection_px_mean")
    checks.check("the imported result has review errors",
                 summary is not None and summary.observed.all(),
                 f"{summary.mean:.2f} px mean, worst {summary.max:.2f} px at frame "
                 f"{summary.worst_frame} (the solver's own figure: {solver_px:.2f} px)"
                 if summary is not None and summary.observed.any() else "none")

    # -- 3. the review overlay, at the worst frame, zoomed on the actor
    with _override(bpy, area):
        result = bpy.ops.videomocap.jump_worst_frame()
    worst = scene.frame_current
    checks.check("Jump to Worst Frame", result == {'FINISHED'} and summary is not None
                 and worst == summary.worst_frame, f"frame {worst}")
    geos = overlay_review.review_geometry(scene, clip)
    checks.check("the review overlay has a skeleton at this frame",
                 geos and len(geos[-1].bones) == 17 and math.isfinite(geos[-1].frame_error),
                 f"{len(geos)} actor(s), frame error {geos[-1].frame_error:.2f} px" if geos else "")
    yield 1.0  # the movie's frame is decoded in the background
    obj = clip.tracking.objects[ACTOR]
    for t in obj.tracks:  # frame the actor's markers
        t.select = True
    with _override(bpy, area):
        bpy.ops.clip.view_selected()
    for t in obj.tracks:
        t.select = False
    for _ in range(3):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)
    yield 1.0
    # cropped above the status bar, which still shows the Key Poses job's last message
    _snap(bpy, "guide_review.png", checks, crop="1600x878+0+0")

    # -- 4. the 3D viewport: the armature and the force arrows at a frame of contact
    with _override(bpy, area):
        bpy.ops.screen.back_to_previous()
    yield 0.3
    area = _big_area(bpy)
    area.type = 'VIEW_3D'
    yield 0.3
    area = _big_area(bpy)
    with _override(bpy, area):
        if bpy.context.object and bpy.context.object.mode != 'OBJECT':
            bpy.ops.object.mode_set(mode='OBJECT')
    space = area.spaces.active
    space.shading.type = 'SOLID'
    space.shading.color_type = 'OBJECT'
    space.overlay.show_relationship_lines = False
    space.show_region_ui = False
    space.show_region_toolbar = False
    arm.show_in_front = False   # the arrows in front of the shins stay visible
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for e in empties:
        e.select_set(True)
    bpy.context.view_layer.objects.active = empties[0]
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screen_full_area()
    yield 0.3
    area = _big_area(bpy)
    space = area.spaces.active
    space.show_region_ui = False
    space.show_region_toolbar = False

    space.overlay.show_cursor = False

    def frame_view(frame, from_side, pitch=78.0, fill=0.85):
        ui.goto(scene, frame)
        bpy.context.view_layer.update()
        yaw = _view_yaw(_facing_yaw(arm), from_side)
        _frame_on(space, area, _pose_points(bpy, arm, empties), yaw, pitch, fill)
        return space.region_3d.view_distance

    frame_view(VIEW_FRAME, 40.0, pitch=80.0, fill=0.95)
    yield 0.5
    visible = [e.name for e in empties if not e.hide_viewport and e.scale.z > 0.05]
    checks.check(f"force arrows shown at frame {VIEW_FRAME}", len(visible) >= 2,
                 ", ".join(f"{e.name} {e.get('force_N', [0, 0, 0])[2]:.0f} N"
                           for e in empties if e.name in visible))
    _snap(bpy, "guide_viewport.png", checks)

    # -- 5. a character from capsules, bound with automatic weights
    arm.data.pose_position = 'REST'
    bpy.context.view_layer.update()
    body = _capsule_character(bpy, arm)
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    body.select_set(True)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    with _override(bpy, area):
        parented = bpy.ops.object.parent_set(type='ARMATURE_AUTO')
    arm.data.pose_position = 'POSE'
    groups = {g.name for g in body.vertex_groups}
    weighted = sum(1 for v in body.data.vertices if any(g.weight > 0.01 for g in v.groups))
    follow = _weights_follow_bones(arm, body)
    checks.check("character parented with automatic weights",
                 parented == {'FINISHED'} and body.parent == arm and
                 any(m.type == 'ARMATURE' for m in body.modifiers) and
                 weighted == len(body.data.vertices) and follow > 0.9,
                 f"{len(groups)} vertex groups, {weighted}/{len(body.data.vertices)} "
                 f"vertices weighted, {100 * follow:.1f} % mostly on their nearest bone or "
                 "one jointed to it")
    arm.data.display_type = 'STICK'
    arm.show_in_front = True
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    # the arrows would be inside the body (they start at the feet and point up)
    space.show_object_viewport_empty = False
    shots = []
    # one distance for the three frames, so that the figure keeps its size
    distance = max(frame_view(frame, 75.0, pitch=80.0, fill=0.8) for frame in CHARACTER_FRAMES)
    for frame in CHARACTER_FRAMES:
        frame_view(frame, 75.0, pitch=80.0, fill=0.8)
        space.region_3d.view_distance = distance
        yield 0.5
        name = f"guide_character_{frame}.png"
        shots.append(_snap(bpy, name, checks, crop="700x790+450+85"))
    combined = os.path.join(OUT, "guide_character.png")
    done = subprocess.run(["convert", *shots, "+append", "-resize", "1800x", "-colors", "256",
                           combined], capture_output=True, text=True)
    checks.check("guide_character.png", done.returncode == 0, done.stderr.strip())

    # -- 6. the graph editor: the knee and hip torques
    with _override(bpy, area):
        bpy.ops.screen.back_to_previous()
    yield 0.3
    area = _big_area(bpy)
    area.type = 'GRAPH_EDITOR'
    yield 0.3
    area = _big_area(bpy)
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    for b in arm.data.bones:
        b.select = b.name in ("femur.L", "tibia.L")
    wanted = ('pose.bones["femur.L"]["torque_flex"]', 'pose.bones["tibia.L"]["torque_flex"]')
    shown = []
    for o in bpy.data.objects:  # only the two torque curves, of every animated object
        if o.animation_data is None or o.animation_data.action is None:
            continue
        for fc in _fcurves(o):
            fc.hide = o != arm or fc.data_path not in wanted
            fc.select = not fc.hide
            if not fc.hide:
                shown.append(fc.data_path)
    space = area.spaces.active
    space.dopesheet.show_only_selected = False
    space.dopesheet.filter_text = "torque"
    with bpy.context.temp_override(window=win, area=area):
        bpy.ops.screen.screen_full_area()
    yield 0.3
    area = _big_area(bpy)
    ui.goto(scene, GRAPH_FRAME)
    with _override(bpy, area):
        bpy.ops.graph.view_all()
    yield 0.5
    checks.check("torque curves in the graph editor", len(shown) == 2, ", ".join(shown))
    _snap(bpy, "guide_graph.png", checks)

    # -- 7. (no screenshot) a result imported while no clip is active is scored
    # by the Clip Editor's overlay as soon as it shows the clip
    expected = summary
    scene.active_clip = None
    with _override(bpy, area):
        again = bpy.ops.videomocap.import_result(filepath=DEMO_RESULT)
    scene.active_clip = clip
    arm = solve_apply.result_armature(ACTOR)
    unscored = solve_apply.review(arm) is not None and solve_apply.review(arm).errors is None
    with _override(bpy, area):
        bpy.ops.screen.back_to_previous()
    yield 0.3
    area = _big_area(bpy)
    area.type = 'CLIP_EDITOR'
    area.spaces.active.clip = clip
    for _ in range(6):
        bpy.ops.wm.redraw_timer(type='DRAW_WIN_SWAP', iterations=1)
        yield 0.3
    late = solve_apply.review(arm).summary()
    checks.check("a result imported without a clip is scored when the Clip Editor shows it",
                 again == {'FINISHED'} and unscored and late is not None and expected is not None
                 and abs(late.mean - expected.mean) < 1e-6
                 and late.worst_frame == expected.worst_frame,
                 f"{late.mean:.2f} px mean, worst frame {late.worst_frame}" if late else "unscored")
    ui.quit_blender(bpy, checks)


if __name__ == "__main__":
    if "bpy" in sys.modules:   # inside Blender (`blender --python`)
        blender_main()
    else:
        sys.exit(orchestrate(sys.argv[1:]))
