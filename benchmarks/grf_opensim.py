"""Issue 5, table 2: ground reaction forces and joint moments on the OpenSim trials.

Run from the repository root (the data live outside it, in ``../shared/evaldata``
or ``$VIDEOMOCAP_EVALDATA``)::

    .venv/bin/python benchmarks/grf_opensim.py [--trial walk|run|all] [--quick]
        [--fps 60] [--camera known|unknown|lines] [--seed 0] [--out DIR]
        [--key-poses hard|refit|soft] [--force-rate W] [--set NAME=VALUE]
        [--given-soles | --shoes]

For each trial (Gait2354 walking, Rajagopal running; ``solvers.scenes.opensim``):

1. **oracle** - the true 3D motion (markers -> our 18 points -> the skeleton
   with de Leva masses): the total ground reaction force ``m (a_com - g)``
   from the centre of mass's acceleration, against the sum of the two plates;
   and the skeleton's inverse dynamics driven by the measured plates, against
   OpenSim's inverse dynamics (walk only: the run folder has no ``.sto``).
   This row runs today; it validates the data mapping, the mass model and the
   moment sign conventions, and bounds what any reconstruction can reach.
2. **keyframes + physics interpolation** - the 18 points projected through a
   static side-on camera (1280x720) with 2 px noise, about 3.5 % of the
   frames as keyframes (the first, the last and one in or at the end of every
   contact phase), ``track`` observations with 2 px noise at the other
   frames, ground contacts from the plates; the keyframe stage and the physics
   interpolation (``solvers.stages``); the result's contact forces summed per
   foot against the plates and its torques against OpenSim's.  A stage that
   does not exist yet prints "stage not built yet": no number is made up.

Figures: RMSE in % body weight (vertical; horizontal along the direction of
travel, AP; mediolateral, ML) and Pearson correlation; moments: correlation
and RMSE (N m, N m/kg), as computed (table 2b) and low-passed at the cut-off
the reference's inverse-dynamics setup applies to its coordinates (table 2c:
6 Hz for the walk, a zero-lag Butterworth over the result's frames): OpenSim's
moments are those of 6 Hz motion, ours of every frame's.  Windows: walk 0.1-2.4 s (the trial less 0.1 s at
each end, where filters and differences are one-sided), run 0.6-2.6 s (three
strides); ``--quick``: walk 0.4-1.6 s (the span of OpenSim's inverse
dynamics), run 0.83-1.55 s (two steps).
"""

import argparse
import functools
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from solvers import names, stages  # noqa: E402
from solvers.filters import lowpass  # noqa: E402
from solvers.scenes import make_capture, static_camera  # noqa: E402
from solvers.scenes import opensim  # noqa: E402

from benchmarks.settings_options import (add_pose_prior_option, add_settings_options,  # noqa: E402
                                         set_pose_prior, settings_overrides)

EVALDATA = os.environ.get("VIDEOMOCAP_EVALDATA", str(ROOT.parent / "shared" / "evaldata"))

# (loader, full window, quick window) on the recording's clock (s)
TRIALS = {
    "walk": (opensim.load_gait2354_walk, (0.1, 2.4), (0.4, 1.6)),
    "run": (opensim.load_rajagopal_run, (0.6, 2.6), (0.83, 1.55)),
}
JOINTS = (("hip", "femur", "flex"), ("knee", "tibia", "flex"), ("ankle", "metatarsal", "dorsiflex"))
KEYFRAME_FRACTION = 0.035
NOISE_PX = 2.0


# ---------------------------------------------------------------------------
# capture

def contact_keyframes(motion, fraction=KEYFRAME_FRACTION):
    """Keyframes: first, last, one in or at the end of every contact phase, then the largest gaps.

    The contact phases are stabbed greedily (the end of the earliest-ending
    phase without a keyframe), which gives the fewest keyframes that leave no
    contact phase without one; more are added in the middle of the longest
    gaps until ``fraction`` of the frames are keyframes.
    """
    first, last = motion.frame_start, motion.frame_end
    phases = sorted((b, a) for p in names.FOOT_CONTACT_POINTS for a, b in motion.contact_intervals(p))
    keys = {first, last}
    for b, a in phases:
        if not any(a <= k <= b for k in keys):
            keys.add(b)
    target = max(2, int(round(fraction * motion.n_frames)))
    while len(keys) < target:
        k = sorted(keys)
        gaps = np.diff(k)
        i = int(np.argmax(gaps))
        if gaps[i] < 2:
            break
        keys.add(k[i] + gaps[i] // 2)
    return sorted(int(k) for k in keys)


LINE_NOISE_PX = 1.0   # --camera lines: endpoint noise of the marked scene edges


def build_capture(motion, camera_mode, seed, given_soles=False, shoes=False, pose_prior=None):
    cam = static_camera(motion, width=1280, height=720, azimuth_deg=75.0, height_m=1.2)
    keys = contact_keyframes(motion)
    known = camera_mode == "known"
    capture, truth = make_capture(motion, cam, keyframes=keys, noise_px=NOISE_PX, track_noise_px=NOISE_PX,
                                  extrinsics="static" if known else "none", known_focal=known, seed=seed,
                                  known_soles=given_soles)
    set_pose_prior(capture, pose_prior)
    if shoes and not given_soles:    # what the add-on's Shoes and the command line's --shoes say
        from solvers.skeleton import SHOE_LIFT_M
        capture["actors"][0]["footwear_lift_m"] = dict(SHOE_LIFT_M)
    if camera_mode == "lines":
        # the focal length and the world's up from two horizontal edges on each of two
        # walls behind the walker, as Focal Length from Lines measures them
        from solvers.keyframes.vanishing import focal_from_lines
        from solvers.scenes import wall_edges
        rng = np.random.default_rng(2000 + seed)
        a, b = (x + rng.normal(0.0, LINE_NOISE_PX, x.shape) for x in wall_edges(motion, cam, 2))
        m = focal_from_lines(a, b, cam.principal_px, sigma_px=LINE_NOISE_PX)
        capture["camera"]["focal_px"] = m.focal_px
        capture["camera"]["world_up"] = {"direction": [float(x) for x in m.up_camera],
                                         "sigma_deg": max(float(m.up_std_deg), 0.2)}
    return capture, truth


# ---------------------------------------------------------------------------
# metrics

def _rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _corr(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.std() < 1e-12 or b.std() < 1e-12:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _axes(motion):
    """Unit vectors (AP, ML, vertical) of the trial: AP along the pelvis's mean travel."""
    v = np.diff(motion.point("pelvis"), axis=0).mean(axis=0)
    v[2] = 0.0
    ap = v / np.linalg.norm(v)
    up = np.array([0.0, 0.0, 1.0])
    return ap, np.cross(up, ap), up


def grf_figures(pred, ref, motion):
    """RMSE (% BW) and correlation of forces (..., 3) against the reference, per axis."""
    bw = motion.meta["reference"].body_weight_n
    ap, ml, up = _axes(motion)
    out = {}
    for name, ax in (("vert", up), ("ap", ap), ("ml", ml)):
        p, r = pred @ ax, ref @ ax
        out[name] = (100.0 * _rmse(p.ravel(), r.ravel()) / bw, _corr(p.ravel(), r.ravel()))
    return out


def moment_figures(pred, motion, index=slice(None), lowpass_hz=None):
    """{joint: {side: (corr, rmse N m, rmse N m/kg)}} of predicted torques against OpenSim's;
    with ``lowpass_hz`` each predicted series is low-passed first over its finite frames."""
    ref = motion.meta["reference"].moments
    out = {}
    for joint, bone, dof in JOINTS:
        out[joint] = {}
        for side in ("L", "R"):
            name = f"{bone}.{side}.{dof}"
            r = ref[name][index]
            p = np.array(pred[name], float)
            if lowpass_hz:
                span = np.flatnonzero(np.isfinite(p))
                lo, hi = span[0], span[-1] + 1
                p[lo:hi] = lowpass(p[lo:hi], motion.fps, lowpass_hz)
            ok = np.isfinite(r) & np.isfinite(p)
            e = _rmse(p[ok], r[ok]) if ok.any() else float("nan")
            out[joint][side] = (_corr(p[ok], r[ok]) if ok.sum() > 2 else float("nan"), e, e / motion.mass_kg)
    return out


# ---------------------------------------------------------------------------
# the solvers' result in the truth's world

def _world_map(truth_camera, result_camera):
    """Rotation and translation taking the result's world to the truth's (static cameras)."""
    R_t, t_t = truth_camera.R[0], truth_camera.t[0]
    ext = result_camera.extrinsics or {}
    if "static" in ext:
        R_r, t_r = ext["static"]
    elif ext:
        R_r, t_r = ext[sorted(ext, key=lambda k: int(k))[0]]
    else:
        return np.eye(3), np.zeros(3)
    R = R_t.T @ np.asarray(R_r)
    return R, R_t.T @ (np.asarray(t_r) - t_t)


def foot_forces(actor, motion, R):
    """Each foot's summed contact force (F, 3) on the motion's frames, truth's world."""
    out = {s: np.zeros((motion.n_frames, 3)) for s in ("L", "R")}
    for cf in actor.contact_forces:
        if cf.point not in names.FOOT_CONTACT_POINTS:
            continue
        idx = np.asarray(cf.frames) - motion.frame_start
        ok = (idx >= 0) & (idx < motion.n_frames)
        out[cf.point[-1]][idx[ok]] += np.asarray(cf.force)[ok] @ R.T
    return out


def joint_error_cm(actor, motion, R, t):
    idx = np.asarray(actor.frames) - motion.frame_start
    P = np.asarray(actor.joints_world) @ R.T + t
    return 100.0 * float(np.linalg.norm(P - motion.points[idx], axis=-1).mean())


# ---------------------------------------------------------------------------
# rows

def oracle_rows(motion):
    t0 = time.perf_counter()
    model = opensim.model_motion(motion)
    total = opensim.oracle_ground_reaction(motion, model)
    ref = motion.meta["reference"]
    grf = grf_figures(total, ref.total_force(), motion)
    moments = moments_lp = None
    if ref.moments:
        torques, _, _ = opensim.oracle_joint_torques(motion, model)
        moments = moment_figures(torques, motion)
        moments_lp = moment_figures(torques, motion, lowpass_hz=motion.meta.get("id_lowpass_hz"))
    return {"grf_total": grf, "grf_foot": None, "moments": moments, "moments_lowpassed": moments_lp,
            "seconds": time.perf_counter() - t0,
            "fit_mm": model.meta["model_fit_mm"]}


def pipeline_row(motion, camera_mode, seed, out_dir=None, settings=None, given_soles=False, shoes=False,
                 pose_prior=None):
    """Keyframes + physics interpolation, or the reason there is no number.

    When only the keyframe stage exists it is still run (its key poses'
    3D error and time go in the row's status), so the captures are known to
    be solvable before the interpolation lands.
    """
    from solvers.formats import parse_capture
    from solvers.log import Log

    if not stages.is_built("keyframes"):
        return {"status": "stage not built yet (keyframes, interpolation)"}
    capture_doc, truth = build_capture(motion, camera_mode, seed, given_soles, shoes, pose_prior)
    capture = parse_capture(capture_doc)
    if out_dir:
        from solvers.formats import write_json_atomic
        write_json_atomic(os.path.join(out_dir, f"{motion.name}_capture.json"), capture_doc)
    log = Log()
    timings = {}
    result = None
    for name in ("keyframes", "interpolation"):
        if not stages.is_built(name):
            a = result.actors[0]
            R, t = _world_map(truth.camera, result.camera)
            return {"status": f"stage not built yet ({name}); keyframe stage alone: {a.status}, "
                              f"{len(a.frames)} key poses {joint_error_cm(a, motion, R, t):.1f} cm 3D error, "
                              f"{timings['keyframes']:.1f} s"}
        fn = stages.get_stage(name)
        if name == "interpolation" and settings:
            from solvers.interpolation.problem import Settings
            fn = functools.partial(fn, settings=Settings(**settings))
        t0 = time.perf_counter()
        try:
            result = fn(capture, log) if result is None else fn(capture, result, log)
        except Exception as e:  # a stage's failure is a row, not a crash of the benchmark
            return {"status": f"{name} failed: {type(e).__name__}: {e}"}
        timings[name] = time.perf_counter() - t0
        if not result.converged:
            a = result.actors[0]
            return {"status": f"{name} did not converge ({a.status}): {a.diagnostics.get('message', '')}"}
    if out_dir:
        from solvers.formats import save_result
        save_result(os.path.join(out_dir, f"{motion.name}_result.json"), result)
    actor = result.actors[0]
    R, t = _world_map(truth.camera, result.camera)
    feet = foot_forces(actor, motion, R)
    ref = motion.meta["reference"]
    idx = np.asarray(actor.frames) - motion.frame_start
    pred_feet = np.concatenate([feet["L"][idx], feet["R"][idx]])
    ref_feet = np.concatenate([ref.grf["L"]["force"][idx], ref.grf["R"]["force"][idx]])
    row = {"status": "ok", "seconds": sum(timings.values()),
           "grf_foot": grf_figures(pred_feet, ref_feet, motion),
           "grf_total": grf_figures(feet["L"][idx] + feet["R"][idx], ref.total_force()[idx], motion),
           "joint_error_cm": joint_error_cm(actor, motion, R, t), "moments": None,
           "keyframes": len(capture_doc["actors"][0]["keyframes"])}
    if ref.moments and actor.torque_names:
        pred = {}
        for joint, bone, dof in JOINTS:
            for side in ("L", "R"):
                n = f"{bone}.{side}.{dof}"
                full = np.full(motion.n_frames, np.nan)
                if n in actor.torque_names:
                    full[idx] = actor.torque(n)
                pred[n] = full
        row["moments"] = moment_figures(pred, motion)
        row["moments_lowpassed"] = moment_figures(pred, motion, lowpass_hz=motion.meta.get("id_lowpass_hz"))
    return row


# ---------------------------------------------------------------------------
# printing

def _f(x, fmt="{:6.1f}"):
    return "   n/a" if x is None or not np.isfinite(x) else fmt.format(x)


def print_grf_table(rows):
    print("\nTable 2a - ground reaction force against the force plates (RMSE % body weight, Pearson r)")
    head = (f"{'trial':6} {'method':42} {'frames':>6} {'kf %':>5} | {'vert':>6} {'r':>5} {'AP':>6} {'r':>5} "
            f"{'ML':>6} | {'foot vert':>9} {'r':>5} {'foot AP':>7} {'r':>5} | {'3D cm':>5} {'time s':>7}")
    print(head)
    print("-" * len(head))
    for trial, motion, method, row in rows:
        prefix = f"{trial:6} {method:42} {motion.n_frames:6d}"
        if row.get("status", "ok") != "ok":
            print(f"{prefix} {'':>5} | {row['status']}")
            continue
        kf = row.get("keyframes")
        kfp = f"{100.0 * kf / motion.n_frames:5.1f}" if kf else "     "
        g = row["grf_total"]
        line = (f"{prefix} {kfp} | {_f(g['vert'][0])} {_f(g['vert'][1], '{:5.2f}')} {_f(g['ap'][0])} "
                f"{_f(g['ap'][1], '{:5.2f}')} {_f(g['ml'][0])} |")
        gf = row.get("grf_foot")
        if gf:
            line += (f" {_f(gf['vert'][0], '{:9.1f}')} {_f(gf['vert'][1], '{:5.2f}')} "
                     f"{_f(gf['ap'][0], '{:7.1f}')} {_f(gf['ap'][1], '{:5.2f}')} |")
        else:
            line += f" {'(total only)':>29} |"
        line += f" {_f(row.get('joint_error_cm'), '{:5.1f}')} {_f(row.get('seconds'), '{:7.1f}')}"
        print(line)


def print_moment_table(rows, key="moments"):
    if key == "moments":
        print("\nTable 2b - hip/knee/ankle flexion moments against OpenSim inverse dynamics "
              "(r, RMSE N m, RMSE N m/kg; left / right)")
    else:
        hz = {motion.meta.get("id_lowpass_hz") for _, motion, _, _ in rows} - {None}
        if not hz:      # no trial with OpenSim's inverse dynamics (the run): table 2b said so
            return
        print(f"\nTable 2c - the same, each moment low-passed at {', '.join(f'{h:g}' for h in sorted(hz))} Hz "
              "first, as the reference's inverse dynamics filters its coordinates")
    head = (f"{'trial':6} {'method':42} {'joint':6} | {'r L':>5} {'r R':>5} | {'N m L':>6} {'N m R':>6} | "
            f"{'/kg L':>5} {'/kg R':>5}")
    print(head)
    print("-" * len(head))
    for trial, motion, method, row in rows:
        prefix = f"{trial:6} {method:42}"
        if row.get("status", "ok") != "ok":
            print(f"{prefix} {'':6} | {row['status']}")
            continue
        m = row.get(key)
        if m is None:
            why = ("no OpenSim inverse dynamics in the data" if not motion.meta["reference"].moments
                   else "the result has no torques")
            print(f"{prefix} {'':6} | {why}")
            continue
        for joint, _, _ in JOINTS:
            L, R = m[joint]["L"], m[joint]["R"]
            print(f"{prefix} {joint:6} | {_f(L[0], '{:5.2f}')} {_f(R[0], '{:5.2f}')} | {_f(L[1])} {_f(R[1])} | "
                  f"{_f(L[2], '{:5.2f}')} {_f(R[2], '{:5.2f}')}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trial", choices=("walk", "run", "all"), default="all")
    p.add_argument("--quick", action="store_true", help="short windows (walk 0.4-1.6 s, run 0.83-1.55 s)")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate of the synthetic video (default 60)")
    p.add_argument("--camera", choices=("known", "unknown", "lines"), default="known",
                   help="static camera with known pose and focal length, or neither (paper §4.1), "
                        "or neither with the focal length and the world's up measured from wall "
                        "edges (two on each of two walls, 1 px; Focal Length from Lines)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="write each capture and result here")
    p.add_argument("--given-soles", action="store_true",
                   help="give the solve the subject's sole heights (sole_heights_m): the shod runner's "
                        "are far above the anthropometric default")
    p.add_argument("--shoes", action="store_true",
                   help="say the subject wears shoes (footwear_lift_m: 3 cm under heel and ball, as the "
                        "add-on's Shoes and the command line's --shoes)")
    add_settings_options(p, ("hard", "refit", "soft"), "the interpolation")
    add_pose_prior_option(p)
    args = p.parse_args(argv)
    if not os.path.isdir(os.path.join(EVALDATA, "opensim")):
        print(f"error: {EVALDATA}/opensim not found; set VIDEOMOCAP_EVALDATA to the evaldata folder",
              file=sys.stderr)
        return 2
    if args.out:
        os.makedirs(args.out, exist_ok=True)
    settings = settings_overrides(args)
    if settings is None:
        return 2
    rows = []
    for trial in (("walk", "run") if args.trial == "all" else (args.trial,)):
        loader, full, quick = TRIALS[trial]
        motion = loader(EVALDATA, fps=args.fps, time_range=quick if args.quick else full)
        r = motion.meta["time_range_s"]
        ref = motion.meta["reference"]
        print(f"{trial}: {motion.name} {r[0]:.2f}-{r[1]:.2f} s, {motion.n_frames} frames at {motion.fps:g} fps, "
              f"{motion.mass_kg} kg, {motion.height_m:.2f} m, belt {motion.meta['belt_speed_mps']:.2f} m/s, "
              f"flight {100 * motion.in_flight().mean():.0f} % of frames, plates low-passed at "
              f"{ref.grf_lowpass_hz:g} Hz")
        oracle = oracle_rows(motion)
        print(f"  oracle: skeleton fit to the points {oracle['fit_mm'][0]:.1f} mm mean, "
              f"{oracle['fit_mm'][1]:.1f} mm max; {oracle['seconds']:.1f} s")
        rows.append((trial, motion, "oracle: true 3D motion (m(a_com-g), ID)", oracle))
        rows.append((trial, motion, "keyframes + physics interpolation",
                     pipeline_row(motion, args.camera, args.seed, args.out, settings, args.given_soles,
                                  args.shoes, args.pose_prior)))
    print_grf_table(rows)
    print_moment_table(rows)
    print_moment_table(rows, "moments_lowpassed")
    print("\nTargets (issue 5): vertical GRF RMSE <= 8 % BW on walking; the oracle bounds what a "
          "reconstruction from these points and this mass model can reach.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
