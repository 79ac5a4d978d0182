"""Solve, review and refine in the REAL Blender's UI; prints PASS/FAIL lines.

Run in a Blender with a window (Xvfb), after the Linux zip (``make build
PLATFORM=linux-x64``) was installed into the same ``BLENDER_USER_RESOURCES``; from the
repository root, as root:

    ../shared/real-blender/run.sh -- bash -c 'export BLENDER_USER_RESOURCES=/tmp/vm-user;
        blender --command extension install-file -r user_default -e \\
            /project/dist/videomocap-0.1.0-linux_x64.zip &&
        ui blender --factory-startup --enable-event-simulate \\
            --python /project/tests/real/check_solve_ui.py'

What it checks, driving the UI with simulated events as a user would:

1. Key Poses invoked in the Clip Editor runs modal: the operator returns at once, the
   solver runs in a subprocess (Blender keeps drawing), the status bar shows the job;
   the result armature appears when it ends.
2. The review overlay draws the reprojected skeleton where the joints are: the pixels
   of the screenshot at the expected joint positions have the overlay's colours.
3. Esc cancels a running job: no new result, the previous one untouched.
4. Interpolate (when the stage is built): every frame and the force arrows imported.
5. Drag Joint: press on a reprojected joint, drag, release: a keyed marker at the frame,
   then the segment is re-solved and merged.
6. No exception from the add-on's panels (moved to the sidebar's open tab), overlay or
   operators; Blender quits with status 0 (casadi and IPOPT never ran in its process).

Screenshots go to ``out/real-ui/`` (set VIDEOMOCAP_SHOTS to change).  Exit status 1
when a check failed (``--python-exit-code`` does not cover timers: the script quits
with the status itself).
"""

import os
import subprocess
import sys
import tempfile
import time
import traceback

import bpy
import addon_utils

MODULE = "bl_ext.user_default.videomocap"
SHOTS = os.environ.get("VIDEOMOCAP_SHOTS", "/project/out/real-ui")
results = []


def record(name, ok, detail=""):
    results.append(bool(ok))
    print("{}: {}{}".format("PASS" if ok else "FAIL", name, ": " + detail if detail else ""),
          flush=True)


def snap(name):
    os.makedirs(SHOTS, exist_ok=True)
    path = os.path.join(SHOTS, name)
    subprocess.run(["snap", path], check=False)
    return path


def pixels(path):
    import numpy as np
    import cv2
    img = cv2.imread(path)
    return None if img is None else img[:, :, ::-1].astype(np.int32)  # RGB


def enable():
    errors = []
    addon_utils.extensions_refresh(ensure_wheels=True, addon_modules_pending=[MODULE])
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=errors.append)
    assert mod is not None and not errors, errors
    import importlib
    return importlib.import_module(MODULE)


errors = []


def watch_errors():
    """Record exceptions Blender prints from draw callbacks, panels and modal handlers."""
    previous = sys.excepthook

    def hook(kind, value, tb):
        text = "".join(traceback.format_exception(kind, value, tb))
        if any(m in text for m in ("panels_solve", "overlay_review", "solve_ops", "solve_apply",
                                   "jobs.py")):
            errors.append(text)
        previous(kind, value, tb)

    sys.excepthook = hook


def show_panels_in_default_tab(pkg):
    """Move the Solve / Review / Refine panels to the sidebar's default tab, so that they
    draw (Region.active_panel_category is read-only) and the screenshots show them."""
    module = pkg.videomocap_addon.panels_solve
    for cls in reversed(module.classes):
        bpy.utils.unregister_class(cls)
    for cls in module.classes:
        cls.bl_category = "Footage"  # the right sidebar's tab open by default
        bpy.utils.register_class(cls)


def build_scene(pkg):
    scenes = __import__(MODULE + ".solvers.scenes.scene", fromlist=["make_scene"])
    capture_io = pkg.videomocap_addon.capture_io
    folder = tempfile.mkdtemp(prefix="vm-real-ui-")
    _cleanup.append(folder)
    made = scenes.make_scene("jump", "static_known", out_dir=folder, render=True,
                             track_noise_px=0.5, seed=1)
    scene = bpy.context.scene
    clip = bpy.data.movieclips.load(made.video_path)
    clip.tracking.camera.sensor_width = 36.0
    scene.active_clip = clip
    doc = dict(made.capture)
    doc["video"] = dict(doc["video"], path=made.video_path)
    capture_io.import_capture(scene, clip, doc)
    scene.frame_start, scene.frame_end = 1, doc["video"]["frame_end"]
    return clip, made


def clip_editor(clip):
    window = bpy.context.window_manager.windows[0]
    area = max(window.screen.areas, key=lambda a: a.width * a.height)
    area.type = 'CLIP_EDITOR'
    space = area.spaces.active
    space.clip = clip
    space.show_region_ui = True
    for r in area.regions:
        if r.type == 'UI':
            try:
                r.active_panel_category = "VideoMocap"   # the panels draw (and are shot)
            except (AttributeError, TypeError, ValueError) as err:
                print("cannot show the VideoMocap tab:", err, flush=True)
    region = next(r for r in area.regions if r.type == 'WINDOW')
    return window, area, region


class Steps:
    """A timer-driven sequence: each step returns seconds to wait, or None when done."""

    def __init__(self, pkg, clip, made):
        self.pkg, self.clip, self.made = pkg, clip, made
        self.addon = pkg.videomocap_addon
        self.jobs = self.addon.jobs
        self.apply = self.addon.solve_apply
        self.window = self.area = self.region = None
        self.gen = self.run()
        self.t0 = time.monotonic()

    def tick(self):
        try:
            return next(self.gen)
        except StopIteration:
            finish()
            return None
        except Exception:
            traceback.print_exc()
            record("UI sequence", False, "exception (see traceback)")
            finish()
            return None

    def ctx(self):
        return bpy.context.temp_override(window=self.window, area=self.area, region=self.region)

    def wait_job(self, timeout=120):
        t = time.monotonic()
        while self.jobs.active_job() is not None and time.monotonic() - t < timeout:
            yield 0.2

    def joint_pixels(self, frame):
        """Window pixel (x, y from the top) of every reprojected joint at clip ``frame``."""
        rev = self.apply.review(self.apply.result_armature("athlete"))
        co = self.apply.reprojected_markers(self.clip, rev, frame)
        v2d = self.region.view2d
        win_h = self.window.height
        out = {}
        for j, name in enumerate(self.pkg.solvers.names.POINTS):
            if co[j][0] == co[j][0]:
                x, y = v2d.view_to_region(float(co[j][0]), float(co[j][1]), clip=False)
                out[name] = (self.region.x + x, win_h - (self.region.y + y), x, y)
        return out

    def run(self):
        self.window, self.area, self.region = clip_editor(self.clip)
        yield 1.0
        scene = bpy.context.scene

        # 1. Key Poses, modal
        with self.ctx():
            ret = bpy.ops.videomocap.solve_key_poses('INVOKE_DEFAULT')
        job = self.jobs.active_job()
        record("Key Poses returns at once and runs in a subprocess",
               ret == {'RUNNING_MODAL'} and job is not None and job.pid is not None
               and job.pid != os.getpid(), "{} pid {}".format(ret, job and job.pid))
        yield 0.3
        snap("01_running.png")
        for wait in self.wait_job():
            yield wait
        arm = self.apply.result_armature("athlete")
        record("the result armature is imported when the job ends", arm is not None,
               str(self.jobs.last_outcome))
        if arm is None:
            return

        # 2. overlay pixels
        key = self.made.capture["actors"][0]["keyframes"][2]
        scene.frame_set(self.addon.conversions.clip_to_scene_frame(self.clip, key))
        with self.ctx():
            bpy.ops.clip.view_all(fit_view=True)
        self.area.tag_redraw()
        yield 1.0
        path = snap("02_overlay_frame{}.png".format(key))
        img = pixels(path)
        joints = self.joint_pixels(key)
        hits = 0
        for name, (x, y, _, _) in joints.items():
            x, y = int(round(x)), int(round(y))
            patch = img[max(y - 2, 0):y + 3, max(x - 2, 0):x + 3].reshape(-1, 3)
            left = ((patch[:, 2] > 180) & (patch[:, 0] < 140)).any()     # blue-ish
            right = ((patch[:, 0] > 200) & (patch[:, 2] < 140)).any()   # red-ish
            centre = (patch.min(axis=1) > 200).any()                    # white
            hits += bool(left if name.endswith(".L") else right if name.endswith(".R") else centre)
        record("the overlay draws the joints where the camera sees them",
               hits >= 0.8 * len(joints), "{}/{} joints coloured at their pixels".format(hits, len(joints)))

        # 3. Esc cancels
        before = arm.as_pointer(), arm.get(self.apply.REVISION_PROP)
        with self.ctx():
            bpy.ops.videomocap.solve_key_poses('INVOKE_DEFAULT')
        yield 0.05
        self.window.event_simulate(type='ESC', value='PRESS')
        self.window.event_simulate(type='ESC', value='RELEASE')
        for wait in self.wait_job(30):
            yield wait
        arm = self.apply.result_armature("athlete")
        record("Esc cancels and keeps the previous result",
               self.jobs.last_outcome.get("state") == "CANCELLED" and arm is not None
               and (arm.as_pointer(), arm.get(self.apply.REVISION_PROP)) == before,
               str(self.jobs.last_outcome))

        # 4. Interpolate (casadi + IPOPT, in the subprocess) when the stage is built
        # (by its file: importing the stage here would load casadi into Blender)
        built = os.path.isfile(os.path.join(self.jobs.extension_root(), "solvers",
                                            "interpolation", "pipeline.py"))
        record("the interpolation stage is installed", built)
        if built:
            with self.ctx():
                bpy.ops.videomocap.interpolate('INVOKE_DEFAULT')
            yield 2.0
            snap("03_interpolating.png")
            for wait in self.wait_job(300):
                yield wait
            arm = self.apply.result_armature("athlete")
            rev = self.apply.review(arm) if arm is not None else None
            forces = [o for o in bpy.data.objects if o.get("videomocap_role") == "force"]
            record("Interpolate imports every frame and the force arrows",
                   rev is not None and len(rev.frames) == self.made.capture["video"]["frame_end"]
                   and bool(forces), "{}; {} force empties".format(self.jobs.last_outcome, len(forces)))
            before = arm.as_pointer(), arm.get(self.apply.REVISION_PROP)
            self.area.tag_redraw()
            yield 0.5

        # 5. Drag Joint on the left knee, 15 px to the right
        x, y, rx, ry = self.joint_pixels(key)["knee.L"]
        wx, wy = int(self.region.x + rx), int(self.region.y + ry)   # window coords, y up
        self.window.event_simulate(type='MOUSEMOVE', value='NOTHING', x=wx, y=wy)
        yield 0.2
        with self.ctx():
            ret = bpy.ops.videomocap.drag_joint('INVOKE_DEFAULT')
        yield 0.2
        self.window.event_simulate(type='LEFTMOUSE', value='PRESS', x=wx, y=wy)
        yield 0.1
        self.window.event_simulate(type='MOUSEMOVE', value='NOTHING', x=wx + 15, y=wy)
        yield 0.3
        snap("04_dragging.png")
        self.window.event_simulate(type='LEFTMOUSE', value='RELEASE', x=wx + 15, y=wy)
        yield 0.5
        obj = self.clip.tracking.objects["athlete"]
        marker = obj.tracks["knee.L"].markers.find_frame(key, exact=True)
        v2d = self.region.view2d
        target = v2d.region_to_view(rx + 15, ry)
        ok = marker is not None and marker.is_keyed and \
            abs(marker.co[0] + obj.tracks["knee.L"].offset[0] - target[0]) < 2e-3
        record("Drag Joint writes the keyed marker where it was released", ok,
               "{} marker {} target {}".format(ret, tuple(marker.co) if marker else None, target))
        for wait in self.wait_job():
            yield wait
        arm = self.apply.result_armature("athlete")
        outcome = self.jobs.last_outcome
        frames = self.apply.review(arm).motion.frames if arm is not None else []
        record("the drag's segment is re-solved and merged",
               arm is not None and arm.get(self.apply.REVISION_PROP) != before[1]
               and outcome.get("state") == "SUCCEEDED" and "re-solved" in (outcome.get("text") or "")
               and len(frames) == 74, str(outcome))
        self.area.tag_redraw()
        yield 0.5
        snap("05_after_drag.png")


_steps = None
_cleanup = []


def finish():
    record("no exception from the add-on's panels, overlay and operators", not errors,
           errors[0].strip().splitlines()[-1] if errors else "")
    failed = results.count(False)
    import shutil
    for folder in _cleanup:
        shutil.rmtree(folder, ignore_errors=True)
    print("check_solve_ui: {} passed, {} failed".format(results.count(True), failed), flush=True)
    bpy.ops.wm.quit_blender()
    # quit_blender exits with status 0; a failure must show in the exit status too
    if failed:
        os._exit(1)


def main():
    global _steps
    print("Blender {} (Python {})".format(bpy.app.version_string, sys.version.split()[0]), flush=True)
    bpy.context.preferences.view.show_splash = False  # it would cover the Clip Editor
    try:
        pkg = enable()
        watch_errors()
        show_panels_in_default_tab(pkg)
        clip, made = build_scene(pkg)
    except Exception:
        traceback.print_exc()
        record("set-up", False)
        finish()
        return
    _steps = Steps(pkg, clip, made)
    bpy.app.timers.register(_steps.tick, first_interval=1.0)


main()
