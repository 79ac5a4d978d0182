"""Issue 5, table 1 and speed: the physics-based interpolation on recorded motion.

Run from the repository root (the data live in ``../shared/evaldata`` or
``$VIDEOMOCAP_EVALDATA``)::

    .venv/bin/python benchmarks/interpolation.py [--quick] [--motions cmu,jump,run,walk]
        [--no-speed] [--repeat 3] [--key-poses auto|hard|refit|soft] [--force-rate W]
        [--set NAME=VALUE] [--seeds 0 1 2] [--estimated-keys]
        [--floor lowest|flat] [--contact-tol M] [--contact-above-stance] [--hand-contacts]

Accuracy (table 1).  Each motion (CMU 01_01 jumps; DeepMimic jump, run, walk)
is made exactly representable by the skeleton (``Motion.rigidified``),
resampled to 30 fps, seen by a static camera (``scenes.static_camera``), and
annotated as ``scenes.make_capture`` does: ``track`` observations with
sigma = 2 px at every in-between frame, 11 of the 18 points tracked, about
3.5 % of the frames as keyframes (evenly spaced, the first and last
included) with their true key poses, ground contacts detected from the data
(``solvers.scenes.detect_ground_contacts``: a foot point within 5 cm of the
floor and slower than 0.5 m/s; ``--contact-tol`` and ``--contact-above-stance``
change the 5 cm and measure it from each point's own stance level), the floor
under the lowest slow sole (``--floor flat``: where the feet stand flat).
The held-out DeepMimic clips run too (``--motions backflip,cartwheel``; a
cartwheel needs ``--hand-contacts``: the hands on the floor marked as fixed
contacts, ``solvers.scenes.detect_hand_contacts``).
The key poses are exact so the table measures the interpolation alone (table
2, ``benchmarks/grf_opensim.py``, runs the whole pipeline).  Methods, as in the
paper's comparison:

``linear``        linear interpolation of the key poses in joint space;
``no image``      physics and smoothness, no image term (image weight 0);
``no physics``    image + smoothness + contact positions, no dynamics;
``full``          the method: image + physics (root rows exact) + torques;
``exact tracks``  the method on noise-free tracks (true key poses only): how near a
                  motion that obeys the physics model comes to the recording;
``recording``     the recorded motion itself (its flight |a - g| says how far it is
                  from ballistic: the DeepMimic run falls at up to 3.9 g in flight).

Figures: 3D joint error (cm, mean over frames and points); contact slide (mm,
mean distance of a contact point from its place over its phase); ground
penetration (mm, deepest sole below z = 0); flight: mean |CoM acceleration -
g| (m/s^2) over frames whose neighbours are airborne too; root residual (max,
% body weight); runtime (s, the interpolation stage, 2 processes).

Speed: one 20-frame segment (setup + solve, the firm pass and the relaxed
one: ``solvers.interpolation.relax``), a 100-frame clip (4 keyframes)
with the key poses held and refitted (the default for the keyframe stage's),
and 50 against 100 frames (the issue asks 2N <= 2.2 x N); each timed
``--repeat`` times, minimum and median of the wall time and of the CPU time
(this process and its segment workers) printed: the machine is shared, and
the CPU time is the steadier figure.  The header says how the frame Functions
ran (``framemodel.frame_mode``): the Linux extension's compiled ones with
``tools/build_frames.py --unpack out/frames`` then ``PYTHONPATH=out/frames``;
casadi's virtual machine without (or with ``VIDEOMOCAP_COMPILE=0``).
"""

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers import dynamics, names  # noqa: E402
from solvers.formats import parse_capture  # noqa: E402
from solvers.interpolation import dynamics_link, framemodel  # noqa: E402
from solvers.interpolation import problem as pr  # noqa: E402
from solvers.interpolation import relax  # noqa: E402
from solvers.interpolation.pipeline import interpolate  # noqa: E402
from solvers.interpolation.reference import keyframe_result_from_truth, linear_interpolation  # noqa: E402
from solvers.log import Log  # noqa: E402
from solvers.scenes.cameras import static_camera  # noqa: E402
from solvers.scenes.capture_builder import make_capture  # noqa: E402
from solvers.scenes.evaldata import detect_hand_contacts  # noqa: E402
from solvers.scenes.motions import contact_intervals  # noqa: E402
from solvers.skeleton import DOF_NAMES, forward_kinematics  # noqa: E402

from benchmarks.settings_options import (add_contact_options, add_pose_prior_option,  # noqa: E402
                                         add_settings_options, contact_options, set_pose_prior,
                                         settings_overrides)

G = 9.81
NOISE_PX = 2.0
TRACKED = ("head", "pelvis", "elbow.L", "elbow.R", "wrist.L", "wrist.R", "knee.L", "knee.R",
           "ankle.L", "ankle.R", "toe.R")           # 11 of the 18 points


def evaldata():
    d = os.environ.get("VIDEOMOCAP_EVALDATA") or str(ROOT.parent / "shared" / "evaldata")
    return Path(d)


def load(name, quick, contacts=None, floor="lowest"):
    """The motion ``name``; ``contacts``, ``floor``: the loaders' ``contact_options`` (None:
    their defaults) and ``floor``."""
    from solvers.scenes.evaldata import load_bvh, load_deepmimic
    base = evaldata()
    if name == "cmu":
        m = load_bvh(str(base / "cmu_fairmotion" / "01_01.bvh"), fps=30.0, contact_options=contacts,
                     floor=floor)
        n = 120 if quick else 240
        m = replace(m, points=m.points[:n], ground_contacts={k: v[:n] for k, v in m.ground_contacts.items()})
    else:
        m = load_deepmimic(str(base / "deepmimic" / f"humanoid3d_{name}.txt"), fps=30.0,
                           contact_options=contacts, floor=floor)
    return m.rigidified()


def scene(motion, seed=0, key_fraction=0.035, estimated=False, track_noise_px=None, hands=False,
          pose_prior=None):
    """Capture, truth and keyframe result: the true key poses, or (``estimated``) the
    keyframe stage's from keyframe annotations with the same 2 px noise.
    ``track_noise_px``: the tracks' noise (default ``NOISE_PX``); ``hands``: the hands
    resting on the floor marked as fixed contacts (``detect_hand_contacts``); ``pose_prior``:
    the actor's ``pose_prior`` (None: the default)."""
    nk = max(2, int(round(key_fraction * motion.n_frames)) + 1)
    track = NOISE_PX if track_noise_px is None else track_noise_px
    doc, truth = make_capture(motion, static_camera(motion), keyframes=nk,
                              noise_px=NOISE_PX if estimated else 0.0, track_noise_px=track, seed=seed)
    set_pose_prior(doc, pose_prior)
    actor = doc["actors"][0]
    if hands:
        for point, mask in detect_hand_contacts(motion.points, motion.fps).items():
            actor["contacts"] += [{"kind": "fixed", "point": point, "start": a, "end": b}
                                  for a, b in contact_intervals(mask, motion.frame_start)]
    actor["observations"] = [o for o in actor["observations"]
                             if o["source"] != "track" or o["point"] in TRACKED]
    actor["track_points"] = list(TRACKED)
    capture = parse_capture(doc)
    if estimated:
        from solvers import stages
        return capture, truth, stages.get_stage("keyframes")(capture, Log())
    return capture, truth, keyframe_result_from_truth(capture, truth)


def metrics(q, truth, lengths, mass, sole, capture, seconds, status, root_pct=None, toe_roll_s=0.0):
    """``toe_roll_s``: the method's ``Settings.toe_roll_s``; over those frames before a
    take-off the ball rolls about its toe tip, and the tip's slide (about its mean over
    them) is measured instead."""
    X = forward_kinematics(q, lengths)
    err = float(np.linalg.norm(X - truth.points, axis=-1).mean()) * 100.0
    slides, pen = [], 0.0
    contacts = capture.actors[0].contacts
    frames = np.arange(1, len(q) + 1)
    rolls = pr.toe_roll_frames(frames, [c for c in contacts if c.kind == "ground"],
                               [c for c in contacts if c.kind == "fixed"], 1.0 / capture.video.fps,
                               toe_roll_s)
    for c in contacts:
        if c.kind != "ground":
            continue
        j = names.POINT_INDEX[c.point]
        f = np.arange(c.start, c.end + 1)
        roll = np.isin(f, sorted(rolls.get(c.point, ())))
        p = X[c.start - 1:c.end, j][~roll]
        slides.extend(np.linalg.norm(p[:, :2] - p[:, :2].mean(0), axis=1))
        if roll.any():
            # the rolling ball's contact is its tip: its slide about its own mean, as a phase's
            side = c.point[-2:]
            i = f[roll] - 1
            tip = framemodel.tip_position(X[i, j], X[i, names.POINT_INDEX["ankle" + side]], lengths, side,
                                          sole["toe"], fraction=pr.tip_fraction(capture.actors[0]))
            slides.extend(np.linalg.norm(tip[:, :2] - tip[:, :2].mean(0), axis=1))
    for point in names.FOOT_CONTACT_POINTS:
        h = sole["ankle" if point.startswith("ankle") else "toe"]
        pen = max(pen, float(np.max(h - X[:, names.POINT_INDEX[point], 2])))
    prm = dynamics_link.body_parameters(lengths, mass)
    com = dynamics.com_position(q, lengths, prm)
    touching = np.zeros(len(q), bool)
    for c in capture.actors[0].contacts:
        touching[c.start - 1:c.end] = True
    dt = 1.0 / capture.video.fps
    flight = [i for i in range(1, len(q) - 1) if not touching[i - 1:i + 2].any()]
    fl = None
    if flight:
        acc = (com[2:] - 2 * com[1:-1] + com[:-2]) / dt ** 2
        fl = float(np.mean([np.linalg.norm(acc[i - 1] - [0, 0, -G]) for i in flight]))
    return {"err_cm": err, "slide_mm": float(np.mean(slides)) * 1000 if slides else 0.0,
            "pen_mm": max(pen, 0.0) * 1000, "flight": fl, "root_pct": root_pct, "s": seconds,
            "status": status}


def run_motion(name, quick, overrides=None, estimated=False, seed=0, contacts=None, floor="lowest",
               hands=False, pose_prior=None):
    motion = load(name, quick, contacts, floor)
    capture, truth, kr = scene(motion, seed=seed, estimated=estimated, hands=hands, pose_prior=pose_prior)
    keys = np.array(capture.actors[0].keyframes)
    frames = np.arange(keys[0], keys[-1] + 1)
    mass = capture.actors[0].mass_kg
    rows = {}
    if estimated:
        ka = kr.actors[0]
        lengths = np.array([ka.bone_lengths_m[b] for b in names.BONES])
        sole = ka.extra["sole_heights_m"]
        cols = [ka.dof_names.index(d) for d in DOF_NAMES]
        key_q = np.asarray(ka.dof_values, float)[:, cols]
    else:
        lengths, sole, key_q = truth.lengths, truth.sole_heights, truth.q[keys - 1]
    q_lin = linear_interpolation(keys, key_q, frames)
    rows["linear"] = metrics(q_lin, truth, lengths, mass, sole, capture, 0.0, "-")
    over = dict(overrides or {})
    for label, settings, physics in (("no image", pr.Settings(**dict(over, image_weight=0.0)), True),
                                     ("no physics", pr.Settings(**over), False),
                                     ("full", pr.Settings(**over), True)):
        t0 = time.perf_counter()
        res = interpolate(capture, kr, Log(), settings, physics=physics)
        T = time.perf_counter() - t0
        a = res.actors[0]
        d = a.diagnostics
        root = d.get("root_residual_force_N_max")
        # the result's own skeleton (bone lengths, soles): the same as the keyframe result's
        # today, not if a stage ever solves them again (docs/design/patches/stance_soles.patch)
        rows[label] = metrics(a.dof_values, truth, np.array([a.bone_lengths_m[b] for b in names.BONES]),
                              mass, a.extra["sole_heights_m"], capture, T,
                              d["status"], None if root is None else 100.0 * root / (mass * G),
                              settings.toe_roll_s)
    if not estimated:
        # the same method on exact tracks: how near a motion that obeys the physics model can
        # come to this recording (its own flight |a-g| is in the "recording" row)
        cap0, _, kr0 = scene(motion, seed=seed, track_noise_px=0.0, hands=hands)
        t0 = time.perf_counter()
        res = interpolate(cap0, kr0, Log(), pr.Settings(**over))
        a = res.actors[0]
        root = a.diagnostics.get("root_residual_force_N_max")
        rows["exact tracks"] = metrics(a.dof_values, truth, lengths, mass, sole, cap0,
                                       time.perf_counter() - t0, a.diagnostics["status"],
                                       None if root is None else 100.0 * root / (mass * G),
                                       pr.Settings(**over).toe_roll_s)
    rows["recording"] = metrics(truth.q[frames - 1], truth, truth.lengths, mass, truth.sole_heights,
                                capture, 0.0, "-")
    info = (f"{name}: {motion.n_frames} frames at 30 fps, {len(keys)} keyframes "
            f"({100.0 * len(keys) / motion.n_frames:.1f} %), flight frames {int(motion.in_flight().sum())}")
    return info, rows


def print_table(results):
    head = (f"{'motion':<8} {'method':<11} {'joint err cm':>12} {'slide mm':>9} {'penetr. mm':>10} "
            f"{'flight |a-g|':>12} {'root % mg':>9} {'time s':>7}  status")
    print(head)
    print("-" * len(head))
    for name, (info, rows) in results.items():
        for label, r in rows.items():
            fl = "-" if r["flight"] is None else f"{r['flight']:.2f}"
            root = "-" if r["root_pct"] is None else f"{r['root_pct']:.3f}"
            print(f"{name:<8} {label:<11} {r['err_cm']:>12.2f} {r['slide_mm']:>9.2f} {r['pen_mm']:>10.1f} "
                  f"{fl:>12} {root:>9} {r['s']:>7.2f}  {r['status']}")
    print()
    for name, (info, rows) in results.items():
        print("  " + info)


def cpu_seconds():
    """CPU time of this process and of its finished children (the segment workers)."""
    import resource
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def timed(fn, repeat):
    """(wall min, wall median, CPU min, CPU median) over ``repeat`` runs (s)."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), cpu_seconds()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(cpu_seconds() - c0)
    return min(wall), float(np.median(wall)), min(cpu), float(np.median(cpu))


def speed(repeat):
    from solvers.interpolation.solve import default_workers
    motion = load("cmu", quick=False)
    mode = "frame Functions: " + framemodel.frame_mode()
    print(f"speed (CMU 01_01, 30 fps, 2 px, 11 tracked points; {mode}; wall and CPU s, min / median of "
          f"{repeat} runs; load {os.getloadavg()[0]:.1f})")
    clip = replace(motion, points=motion.points[:100], q=motion.q[:100],
                   ground_contacts={k: v[:100] for k, v in motion.ground_contacts.items()})
    doc, truth = make_capture(clip, static_camera(clip), keyframes=[1, 20, 40, 60, 80, 100],
                              noise_px=0.0, track_noise_px=2.0, seed=0)
    capture = parse_capture(doc)
    kr = keyframe_result_from_truth(capture, truth)
    prob = pr.build_problem(capture, kr, "athlete")
    for i in range(prob.n_segments):
        seg = prob.segment(i)
        box = {}
        # as the segment pool solves it: the firm pull on the swing, then the light one (relax.py)
        t = timed(lambda: box.setdefault("s", relax.solve_relaxed(prob, seg)), repeat)
        sol = box["s"]
        light = sol.stats.get("relaxed") or {}
        print(f"  one segment, frames {seg.frames[0]}..{seg.frames[-1]} ({seg.n} frames): "
              f"wall {t[0]:.2f} / {t[1]:.2f}, CPU {t[2]:.2f} / {t[3]:.2f}, {sol.iterations} iterations "
              f"({light.get('iterations')} of them relaxed, kept {light.get('kept')}), {sol.status}")
        if i == 1:
            break
    for n_frames, keys in ((50, [1, 25, 50]), (100, [1, 34, 67, 100])):
        c = replace(motion, points=motion.points[:n_frames], q=motion.q[:n_frames],
                    ground_contacts={k: v[:n_frames] for k, v in motion.ground_contacts.items()})
        doc, truth = make_capture(c, static_camera(c), keyframes=keys, noise_px=0.0, track_noise_px=2.0,
                                  seed=0)
        capture = parse_capture(doc)
        kr = keyframe_result_from_truth(capture, truth)
        box = {}
        t = timed(lambda: box.setdefault("r", interpolate(capture, kr, Log())), repeat)
        d = box["r"].actors[0].diagnostics
        workers = default_workers(len(keys) - 1, pr.Settings())
        print(f"  clip of {n_frames} frames, {len(keys)} keyframes, {workers} processes: wall {t[0]:.2f} / "
              f"{t[1]:.2f}, CPU {t[2]:.2f} / {t[3]:.2f} ({d['status']}; segments "
              f"{[s['iterations'] for s in d['segments']]} iterations; resimulation "
              f"{d['timings_s'].get('resimulation', 0):.2f} s of the last run)")
    # the default for the keyframe stage's key poses: refitted (two passes over the segments)
    box = {}
    t = timed(lambda: box.setdefault("r", interpolate(capture, kr, Log(), pr.Settings(key_poses="refit"))),
              repeat)
    d = box["r"].actors[0].diagnostics
    print(f"  the same 100 frames, key poses refitted (key_poses=refit, the default for estimated key "
          f"poses): wall {t[0]:.2f} / {t[1]:.2f}, CPU {t[2]:.2f} / {t[3]:.2f} ({d['status']}; held pass "
          f"{[s['iterations'] for s in d['segments']]} iterations, first pass "
          f"{[(s.get('refit') or {}).get('first_pass', {}).get('iterations') for s in d['segments']]})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CMU 120 frames instead of 240")
    ap.add_argument("--motions", default="cmu,jump,run,walk")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    add_settings_options(ap, ("auto", "hard", "refit", "soft"), "table 1")
    add_contact_options(ap)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], metavar="S",
                    help="noise seeds of table 1 (default 0); with several, one table each and "
                         "the full method's joint error per motion over them")
    ap.add_argument("--estimated-keys", action="store_true",
                    help="table 1 with the keyframe stage's key poses (keyframe annotations with "
                         "2 px noise) instead of the true ones: the whole pipeline after tracking")
    ap.add_argument("--hand-contacts", action="store_true",
                    help="mark the hands resting on the floor (wrists within 10 cm of it and still) as "
                         "fixed contacts, as a user marks a cartwheel's (--motions cartwheel)")
    add_pose_prior_option(ap)
    args = ap.parse_args(argv)
    overrides = settings_overrides(args)
    if overrides is None:
        return 2
    if not evaldata().is_dir():
        print(f"evaldata not found at {evaldata()}; set VIDEOMOCAP_EVALDATA")
        return 2
    full = {}
    for seed in args.seeds:
        if len(args.seeds) > 1:
            print(f"noise seed {seed}")
        results = {}
        for name in args.motions.split(","):
            results[name] = run_motion(name, args.quick, overrides, args.estimated_keys, seed,
                                       contact_options(args), args.floor, args.hand_contacts,
                                       args.pose_prior)
            full.setdefault(name, []).append(results[name][1]["full"]["err_cm"])
        print_table(results)
    if len(args.seeds) > 1:
        print("full method, joint error cm per seed (" + ", ".join(str(s) for s in args.seeds) + ") and mean:")
        for name, errs in full.items():
            print(f"  {name:<8} " + " / ".join(f"{e:.2f}" for e in errs) + f"   mean {np.mean(errs):.2f}")
        print(f"  all motions, mean {np.mean([e for v in full.values() for e in v]):.2f}")
    if not args.no_speed:
        print()
        speed(args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
