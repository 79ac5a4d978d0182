"""Issue 7, refinement speed (paper §5.3): a drag correction re-solved through the
long-lived solver process.

Run from the repository root (CMU data in ``../shared/evaldata`` or
``$VIDEOMOCAP_EVALDATA``; without them the procedural jump of ``solvers.scenes``)::

    .venv/bin/python benchmarks/refine.py [--repeat 5] [--frames 100] [--drag-px 10]

(``PYTHONPATH=out/frames`` after ``tools/build_frames.py --unpack out/frames``: the solver
server uses the compiled frame Functions the Linux extension carries; ``VIDEOMOCAP_COMPILE=1``
compiles them on this machine instead; see ``solvers/interpolation/framemodel.py``.)

Scene: CMU 01_01, 30 fps, static camera, sigma = 2 px ``track`` observations of 11
points, keyframes every 20 frames (as ``benchmarks/interpolation.py``'s speed
section), interpolated once in this process.  The correction: the left knee dragged
``--drag-px`` pixels at the middle of the segment 40..60 (a ``drag`` observation),
so the 21-frame segment 40..60 is re-solved.

Figures:

* **re-solve**: time from writing the request to the server's stdin to its
  ``done`` answer (result written), min / median of ``--repeat`` requests, wall
  and the server's CPU time; the first request after start-up separately
  (imports and casadi Functions are paid before the ``ready`` line: its time is
  printed too), and the time to read the written result back (what the add-on
  does before keying it);
* **command line** for comparison: ``python -m solvers reconstruct --from ... --frames``
  in a fresh process (start-up, imports and Function loading included);
* **bone lengths**: the largest difference between the bone lengths measured on the
  re-solved frames' joints and on the other frames' (must be 0: one skeleton), and
  between the result's ``bone_lengths_m`` and the previous result's;
* frames outside the segment identical to the previous result's (count).
"""

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solvers import names  # noqa: E402
from solvers.formats import load_result, parse_capture, save_result  # noqa: E402
from solvers.interpolation.pipeline import interpolate  # noqa: E402
from solvers.interpolation.problem import Settings  # noqa: E402
from solvers.interpolation.reference import keyframe_result_from_truth  # noqa: E402
from solvers.log import Log  # noqa: E402
from solvers.scenes.cameras import static_camera  # noqa: E402
from solvers.scenes.capture_builder import make_capture  # noqa: E402

TRACKED = ("head", "pelvis", "elbow.L", "elbow.R", "wrist.L", "wrist.R", "knee.L", "knee.R",
           "ankle.L", "ankle.R", "toe.R")


def _env():
    """The environment with the repository first on PYTHONPATH (what was there kept after it)."""
    paths = [str(ROOT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths))


def motion(n_frames):
    base = Path(os.environ.get("VIDEOMOCAP_EVALDATA") or ROOT.parent / "shared" / "evaldata")
    bvh = base / "cmu_fairmotion" / "01_01.bvh"
    if bvh.is_file():
        from solvers.scenes.evaldata import load_bvh
        m = load_bvh(str(bvh), fps=30.0)
        label = "CMU 01_01"
    else:
        from solvers.scenes.motions import procedural_jump
        m = procedural_jump(fps=30.0)
        label = "procedural jump (no evaldata)"
    m = m.rigidified()
    n = min(n_frames, m.n_frames)
    m = replace(m, points=m.points[:n], q=m.q[:n],
                ground_contacts={k: v[:n] for k, v in m.ground_contacts.items()})
    return m, label


def scene(n_frames):
    m, label = motion(n_frames)
    keys = list(range(1, m.n_frames + 1, 20))
    if keys[-1] != m.n_frames:
        keys.append(m.n_frames)
    doc, truth = make_capture(m, static_camera(m), keyframes=keys, noise_px=0.0, track_noise_px=2.0,
                              seed=0)
    actor = doc["actors"][0]
    actor["observations"] = [o for o in actor["observations"]
                             if o["source"] != "track" or o["point"] in TRACKED]
    return doc, truth, keys, label


def measured_lengths(X):
    """Per frame, the length of every bone measured on the joints (F, 17)."""
    P = names.POINT_INDEX
    return np.stack([np.linalg.norm(X[:, P[b]] - X[:, P[a]], axis=-1)
                     for a, b in (names.BONE_ENDS[n] for n in names.BONES)], axis=1)


class Server:
    def __init__(self):
        t0 = time.perf_counter()
        self.proc = subprocess.Popen([sys.executable, "-m", "solvers", "serve"], cwd=str(ROOT),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                     bufsize=1, env=_env())
        self.ready = json.loads(self.proc.stdout.readline())
        self.start_s = time.perf_counter() - t0

    def request(self, req):
        t0 = time.perf_counter()
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        while True:
            e = json.loads(self.proc.stdout.readline())
            if e.get("id") == req["id"] and e["event"] == "done":
                return time.perf_counter() - t0, e

    def close(self):
        self.proc.stdin.write('{"op": "shutdown"}\n')
        self.proc.stdin.flush()
        self.proc.wait(timeout=30)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--drag-px", type=float, default=10.0)
    args = ap.parse_args(argv)

    doc, truth, keys, label = scene(args.frames)
    capture = parse_capture(doc)
    t0 = time.perf_counter()
    previous = interpolate(capture, keyframe_result_from_truth(capture, truth), Log(), Settings())
    print(f"{label}: {len(truth.points)} frames, keyframes {keys}; whole interpolation "
          f"{time.perf_counter() - t0:.1f} s, {previous.actors[0].diagnostics['status']}")
    lo, hi = keys[2], keys[3]
    frame = (lo + hi) // 2
    dragged = copy.deepcopy(doc)
    obs = dragged["actors"][0]["observations"]
    o = next(o for o in obs if o["frame"] == frame and o["point"] == "knee.L")
    obs.append(dict(o, uv=[o["uv"][0] + args.drag_px, o["uv"][1]], source="drag"))

    folder = Path(tempfile.mkdtemp(prefix="videomocap-bench-refine-"))
    cap_path, prev_path, out_path = folder / "capture.json", folder / "previous.json", folder / "result.json"
    cap_path.write_text(json.dumps(dragged))
    save_result(str(prev_path), previous)
    req = {"op": "resolve", "capture": str(cap_path), "previous": str(prev_path),
           "output": str(out_path), "frames": [lo, hi]}

    server = Server()
    print(f"solver server: ready after {server.start_s:.2f} s (warm-up {server.ready['warm_s']:.2f} s; "
          f"frame Functions: {server.ready.get('frame_functions')})")
    first, e = server.request(dict(req, id=0))
    if e["exit"] != 0:
        print("re-solve failed:", e.get("error"))
        return 1
    walls, cpus, inner = [], [], []
    for i in range(args.repeat):
        wall, e = server.request(dict(req, id=i + 1))
        walls.append(wall)
        cpus.append(e["cpu_s"])
        inner.append(e["seconds"])
    server.close()
    t0 = time.perf_counter()
    result = load_result(str(out_path))
    read_s = time.perf_counter() - t0
    d = result.actors[0].diagnostics
    n_seg = hi - lo + 1
    print(f"re-solve of frames {lo}..{hi} ({n_seg} frames, knee.L dragged {args.drag_px:g} px at frame "
          f"{frame}), {args.repeat} requests: wall min {min(walls):.3f} / median {np.median(walls):.3f} s, "
          f"server CPU min {min(cpus):.3f} / median {np.median(cpus):.3f} s "
          f"(IPOPT iterations {d['resolve_iterations']}, status {d['status']})")
    print(f"  first request after start-up: {first:.3f} s; reading the result back: {read_s:.3f} s")

    t0 = time.perf_counter()
    cli_out = folder / "cli.json"
    r = subprocess.run([sys.executable, "-m", "solvers", "reconstruct", str(cap_path), "-o", str(cli_out),
                        "--from", str(prev_path), "--frames", f"{lo}..{hi}", "--quiet"], cwd=str(ROOT),
                       env=_env())
    print(f"command line, fresh process: {time.perf_counter() - t0:.2f} s (exit {r.returncode})")

    a, b = previous.actors[0], result.actors[0]
    inside = (b.frames > lo) & (b.frames < hi)
    Lm = measured_lengths(b.joints_world)
    gap = float(np.max(np.abs(Lm[inside].mean(0) - Lm[~inside].mean(0))))
    spread = float(np.max(np.ptp(Lm, axis=0)))
    doc_gap = max(abs(b.bone_lengths_m[n] - a.bone_lengths_m[n]) for n in names.BONES)
    outside = (b.frames < lo) | (b.frames > hi)
    same = int(np.sum(np.all(b.joints_world[outside] == a.joints_world[outside], axis=(1, 2))
                      & np.all(b.dof_values[outside] == a.dof_values[outside], axis=1)
                      & np.all(b.torque_values[outside] == a.torque_values[outside], axis=1)))
    print(f"bone lengths: segment vs rest {gap * 1000:.2e} mm (largest spread over all frames "
          f"{spread * 1000:.2e} mm); result vs previous bone_lengths_m {doc_gap * 1000:.1e} mm")
    print(f"frames outside {lo}..{hi} identical to the previous result: {same} of {int(outside.sum())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
