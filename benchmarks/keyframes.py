"""Accuracy and speed of the keyframe stage (paper §4) on recorded motion.

Run from the repository root::

    .venv/bin/python benchmarks/keyframes.py                 # the full table
    .venv/bin/python benchmarks/keyframes.py --quick         # sigma 2 px, 8 keyframes only
    .venv/bin/python benchmarks/keyframes.py --timing        # 10 keyframes, best of 5 runs
    .venv/bin/python benchmarks/keyframes.py --quick --seeds 10   # steadier: two seeds vary by ~1 cm
    .venv/bin/python benchmarks/keyframes.py --quick --seeds 10 --moments local/cmu_moments

The recorded motions of ``../shared/evaldata`` (CMU 01_01 forward jumps, the
DeepMimic jump and walk; skipped when absent) are projected through

* ``known``: a static camera whose pose and focal length are given, and
* ``unknown``: a static camera of unknown pose and unknown focal length,

at 1280 x 720 pixels (focal = image width, the scenes' static camera framing
the whole motion), with Gaussian annotation noise sigma = 0, 1, 2, 4 px on
every point at 6, 8 and 10 evenly spaced keyframes; every bone gets a
direction hint (the scene generator's 2 cm "parallel" threshold), the ground
contacts come from the recording and ``height_m`` is given.  Each setting is
averaged over ``--seeds`` noise draws.

Figures, per setting:

* ``joint cm``: mean 3D joint error over the 18 points and the keyframes (cm):
  no alignment for the known camera, one similarity transform (rotation,
  translation, scale) over all keyframes for the unknown one;
* ``bone cm``: mean and max absolute bone-length error (cm) against the
  recording's mean lengths (left and right differ in the recordings: a
  symmetric model cannot do better than half their difference);
* ``focal %``: absolute focal-length error (unknown camera);
* ``time s``: wall time of the solve (median over the seeds);
* ``warn``: number of diagnostics warnings.

``--given-soles`` writes the recordings' heel and ball heights into the capture
(``sole_heights_m``), as a user who knows what the actor wears would.

``--contact-tol M`` and ``--contact-above-stance`` label the recordings' ground
contacts otherwise (``solvers.scenes.detect_ground_contacts``; not for ``--moments``):
within M metres of the floor, or of each foot point's own stance level;
``--floor flat`` puts the floor where the feet stand flat, not under the lowest
slow sole.

``--moments DIR`` measures on other recordings instead: CMU clips that are not in
``../shared``, each sampled at 8 moments (15, 25, ..., 85 % of the clip, two
consecutive frames each; ``solvers.scenes.cmu_frames``), the moments as the 8
keyframes, every ground contact one moment long.  This machine's are in
``local/cmu_moments`` (outside the repository; ``docs/design/keyframes.md``,
"Session 9").  The moments lie seconds apart, so the camera frames a larger
area than for the clips above.

``--lines`` measures the focal length the way the add-on's **Focal Length from
Lines** does instead (``solvers.keyframes.vanishing``): the horizontal edges of two
walls at right angles behind the actor (at 30 and 120 degrees to the camera's
view; two or four edges a wall, from its floor line up to 1.8 m, up to 3 m
long; ``solvers.scenes.wall_edges``), their endpoints with the points' noise; then the
unknown-pose solve with that focal length given (joint error after one
similarity alignment, as for the unknown camera); ``--line-sigma`` gives the
endpoints their own noise (sharp edges are marked more precisely than joints).
Edges on the floor alone are
seen too obliquely by this 1.2 m high, nearly level camera: a 2 m floor square
under the actor gave 5-19 % (``docs/design/keyframes.md``, "Session 16").

Targets (issue 3), at sigma = 2 px and 8 keyframes: joint error <= 2.5 cm
(known camera) and <= 3 cm (unknown focal), focal error <= 3 %, bone
lengths within 1.5 cm, <= 0.3 s for 10 keyframes.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers import scenes  # noqa: E402
from solvers.formats import parse_capture  # noqa: E402
from solvers.keyframes.problem import build_problem  # noqa: E402
from solvers.keyframes.solve import solve_problem  # noqa: E402

from benchmarks.settings_options import (add_contact_options, add_pose_prior_option,  # noqa: E402
                                         contact_options, set_pose_prior)

EVALDATA = ROOT.parent / "shared" / "evaldata"
WIDTH, HEIGHT = 1280, 720


MOTIONS = ("cmu", "jump", "walk")


def load_motions(contacts=None, floor="lowest", motions=MOTIONS):
    """The benchmark motions (name, Motion, camera azimuth), those whose files exist;
    ``contacts``, ``floor``: the loaders' ``contact_options`` (None: their defaults) and
    ``floor``; ``motions``: which (``MOTIONS``, and ``"run"``: the DeepMimic run, not in
    the issue's set)."""
    out = []
    bvh = EVALDATA / "cmu_fairmotion" / "01_01.bvh"
    if bvh.exists() and "cmu" in motions:
        m = scenes.load_bvh(str(bvh), fps=30.0, contact_options=contacts, floor=floor)
        # two forward jumps with their run-up and landings (3.7 s)
        out.append(("cmu_01_01", m.subclip(30, 140), 60.0))
    for clip, az in (("jump", 30.0), ("walk", 60.0), ("run", 60.0)):
        if clip not in motions:
            continue
        path = EVALDATA / "deepmimic" / f"humanoid3d_{clip}.txt"
        if path.exists():
            out.append((f"deepmimic_{clip}", scenes.load_deepmimic(str(path), fps=30.0, contact_options=contacts,
                                                                    floor=floor), az))
    return out


def load_moments(directory):
    """The CMU clips' moments in ``directory`` as (name, Motion, camera azimuth); None if unusable."""
    from solvers.scenes.cmu_frames import load_moments as load
    template = EVALDATA / "cmu_fairmotion" / "01_01.bvh"
    if not template.exists() or not Path(directory).is_dir():
        print(f"--moments needs the directory {directory} and the CMU hierarchy of {template}", file=sys.stderr)
        return None
    try:
        motions, skipped = load(directory, template)
    except ValueError as exc:
        print(f"--moments: {exc}", file=sys.stderr)
        return None
    for path in skipped:
        print(f"skipped {path}: a limb was not captured at one of its moments")
    return [(m.name, m, 60.0) for m in motions]


def similarity_align(A, B):
    """``B`` moved by the similarity transform that best matches it to ``A`` (both (N, 3))."""
    ma, mb = A.mean(0), B.mean(0)
    U, S, Vt = np.linalg.svd((A - ma).T @ (B - mb))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt))
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / np.sum((B - mb) ** 2)
    return s * (B - mb) @ R.T + ma


def stated_lens_movie(camera, directory):
    """A real movie (OpenCV's muxer) whose video track states ``camera``'s focal length as
    an iPhone does (``"NN.NNmm"``, its 35 mm equivalent; ``tests/helpers/lens_movie.py``)."""
    import importlib.util

    from solvers.video_metadata import equivalent_from_focal_px
    spec = importlib.util.spec_from_file_location("_lens_movie", ROOT / "tests" / "helpers" / "lens_movie.py")
    lens_movie = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(lens_movie)
    mm = equivalent_from_focal_px(float(camera.focal_px[0]), WIDTH, HEIGHT)
    return lens_movie.phone_movie(Path(directory) / "phone.mov", round(mm, 2))


def run_one(motion, azimuth, camera_kind, noise, K, seed, given_soles=False, line_sigma=None, world_up=True,
            pose_prior=None, stated_lens=None):
    """One solve's figures.  ``camera_kind`` "lines2" / "lines4": unknown pose, the focal
    length (and with ``world_up`` the world's up) measured from 2 / 4 wall edges a wall
    with ``line_sigma`` px of endpoint noise (None: ``noise``)."""
    cam = scenes.static_camera(motion, WIDTH, HEIGHT, azimuth_deg=azimuth)
    known = camera_kind == "known"
    lines = camera_kind.startswith("lines")
    doc, gt = scenes.make_capture(motion, cam, keyframes=K, noise_px=noise, seed=seed,
                                  extrinsics="static" if known else "none", known_focal=known or lines,
                                  known_soles=given_soles)
    set_pose_prior(doc, pose_prior)
    if stated_lens is not None and not known:
        doc["video"]["path"] = str(stated_lens_movie(cam, stated_lens))
    if lines:
        from solvers.keyframes.vanishing import focal_from_lines
        rng = np.random.default_rng(1000 + seed)
        ls = noise if line_sigma is None else line_sigma
        la, lb = (x + rng.normal(0.0, ls, x.shape)
                  for x in scenes.wall_edges(motion, cam, int(camera_kind[5:])))
        measured = focal_from_lines(la, lb, cam.principal_px, sigma_px=max(ls, 1.0))
        if measured.focal_px is None:
            raise RuntimeError(f"{motion.name}: {measured.message}")
        doc["camera"]["focal_px"] = measured.focal_px
        if world_up:   # the walls' edges are horizontal: their plane's normal is the world's up
            doc["camera"]["world_up"] = {"direction": [float(x) for x in measured.up_camera],
                                         "sigma_deg": max(float(measured.up_std_deg), 0.1)}
    problem = build_problem(parse_capture(doc))
    t0 = time.perf_counter()
    sol = solve_problem(problem)
    dt = time.perf_counter() - t0
    G = gt.points[[gt.index(f) for f in problem.frames]]
    X = sol.points
    if not known:  # unknown pose (and focal): one similarity alignment
        X = similarity_align(G.reshape(-1, 3), X.reshape(-1, 3)).reshape(G.shape)
    joint = float(np.mean(np.linalg.norm(X - G, axis=-1)))
    bone = np.abs(sol.lengths - gt.lengths)
    focal = abs(sol.focal[0] / gt.camera.focal_px[0] - 1.0)
    up = np.clip((sol.R[0] @ [0.0, 0.0, 1.0]) @ (cam.R[0] @ [0.0, 0.0, 1.0]), -1.0, 1.0)
    return {"joint": joint, "bone_mean": float(bone.mean()), "bone_max": float(bone.max()),
            "focal": float(focal), "up_deg": float(np.degrees(np.arccos(up))), "time": dt,
            "warn": len(sol.diagnostics["warnings"])}


def table(rows):
    head = (f"{'motion':16s} {'camera':8s} {'sigma':>5s} {'K':>3s} {'joint cm':>9s} {'bone cm':>13s} "
            f"{'focal %':>8s} {'up deg':>7s} {'time s':>7s} {'warn':>5s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        focal = f"{100 * r['focal']:8.2f}" if r["camera"] != "known" else f"{'-':>8s}"
        up = f"{r['up_deg']:7.2f}" if r["camera"] != "known" else f"{'-':>7s}"
        print(f"{r['motion']:16s} {r['camera']:8s} {r['sigma']:5.1f} {r['K']:3d} {100 * r['joint']:9.2f} "
              f"{100 * r['bone_mean']:6.2f} /{100 * r['bone_max']:5.2f} {focal} {up} {r['time']:7.3f} "
              f"{r['warn']:5.1f}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only sigma = 2 px, 8 keyframes")
    parser.add_argument("--timing", action="store_true", help="runtime at 10 keyframes, best of --repeat")
    parser.add_argument("--seeds", type=int, default=2, help="noise draws per setting")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--sigma", type=float, nargs="*", default=None)
    parser.add_argument("--keyframes", type=int, nargs="*", default=None)
    parser.add_argument("--given-soles", action="store_true",
                        help="give the solve the recordings' sole heights (sole_heights_m), as a user "
                             "who knows the footwear would")
    add_contact_options(parser)
    add_pose_prior_option(parser)
    parser.add_argument("--motions", default=",".join(MOTIONS),
                        help="comma-separated, of cmu, jump, walk (the issue's three, the default) and run "
                             "(the DeepMimic run: 24 frames, a runner's poses)")
    parser.add_argument("--stated-lens", action="store_true",
                        help="the unknown camera's video states its lens as an iPhone does (the 35 mm "
                             "equivalent in its metadata, to 0.01 mm): the focal length's first guess")
    parser.add_argument("--lines", action="store_true",
                        help="the focal length measured from 2 and 4 wall edges a direction "
                             "(Focal Length from Lines) instead of the known and unknown cameras")
    parser.add_argument("--line-sigma", type=float, default=None,
                        help="with --lines: noise (px) of the lines' endpoints (default: the points' sigma)")
    parser.add_argument("--no-world-up", action="store_true",
                        help="with --lines: give the solve the measured focal length only, not the world's up")
    parser.add_argument("--moments", type=Path, default=None,
                        help="measure on the CMU clips' moments in this directory (clips_*.txt, offsets_*.txt)")
    args = parser.parse_args()
    if args.moments is not None:
        motions = load_moments(args.moments)
        if motions is None:
            return 2
    else:
        motions = load_motions(contact_options(args), args.floor, tuple(args.motions.split(",")))
    if not motions:
        print(f"no recorded motion in {EVALDATA}; nothing to measure")
        return
    if args.timing:
        print(f"runtime of solve_problem, 10 keyframes, sigma 2 px, best of {args.repeat} runs")
        for name, m, az in motions:
            for kind in ("known", "unknown"):
                ts = [run_one(m, az, kind, 2.0, 10, 0)["time"] for _ in range(args.repeat)]
                print(f"{name:16s} {kind:8s} best {min(ts):.3f} s  median {np.median(ts):.3f} s")
        return
    sigmas = args.sigma if args.sigma is not None else ([2.0] if args.quick else [0.0, 1.0, 2.0, 4.0])
    Ks = args.keyframes if args.keyframes is not None else ([8] if args.quick else [6, 8, 10])
    rows = []
    kinds = ("lines2", "lines4") if args.lines else ("known", "unknown")
    run_one(motions[0][1], motions[0][2], "known", 0.0, 6, 0)      # warm-up (casadi functions)
    lens_dir = tempfile.mkdtemp(prefix="vm-lens-") if args.stated_lens else None
    for name, m, az in motions:
        for kind in kinds:
            for sigma in sigmas:
                for K in Ks:
                    seeds = range(args.seeds) if sigma > 0 else range(1)
                    rs = [run_one(m, az, kind, sigma, K, s, args.given_soles, args.line_sigma,
                                  not args.no_world_up, args.pose_prior, lens_dir) for s in seeds]
                    row = {k: float(np.mean([r[k] for r in rs])) for k in rs[0]}
                    row["time"] = float(np.median([r["time"] for r in rs]))
                    row.update(motion=name, camera=kind, sigma=sigma, K=K)
                    rows.append(row)
    table(rows)
    tgt = [r for r in rows if r["sigma"] == 2.0 and r["K"] == 8]
    if tgt:
        print("\nat sigma 2 px, 8 keyframes (targets: known <= 2.5 cm, unknown <= 3 cm, focal <= 3 %, "
              "bones <= 1.5 cm):")
        for kind in kinds:
            sel = [r for r in tgt if r["camera"] == kind]
            if sel:
                print(f"  {kind:8s} joint {100 * np.mean([r['joint'] for r in sel]):.2f} cm, "
                      f"bone max {100 * max(r['bone_max'] for r in sel):.2f} cm"
                      + (f", focal {100 * np.mean([r['focal'] for r in sel]):.2f} %, up "
                         f"{np.mean([r['up_deg'] for r in sel]):.2f} deg" if kind != "known" else "")
                      + (f"; median over the {len(sel)} clips {100 * np.median([r['joint'] for r in sel]):.2f} cm"
                         if args.moments is not None else ""))


if __name__ == "__main__":
    sys.exit(main())
