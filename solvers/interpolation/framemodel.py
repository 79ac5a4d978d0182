"""The per-frame model of the interpolation as casadi Functions (SX).

One frame's local variables are ``z = [q, qd, qdd, beta, ffix]``:

* ``q, qd, qdd`` (37 each): the pose and its exact spline derivatives;
* ``beta`` (4 x 6): friction-cone coefficients (>= 0) of the six application
  points ``APPLY_POINTS`` (the four foot contact points, then the toe tips),
  in units of the body weight ``m g``; the force of point ``k`` is
  ``m g * D(mu) @ beta[:, k]`` with the basis
  ``D = [(mu, 0, 1), (-mu, 0, 1), (0, mu, 1), (0, -mu, 1)]`` (world axes);
* ``ffix`` (3 x n_fixed): world forces at the fixed-contact points, units of ``m g``.

A ground force acts at the sole point straight below its joint point (at the
sole height), a point of the foot body; a fixed-contact force at the point.
A ball-of-foot contact also carries a force at its toe tip: a point on the
ground ``TOE_TIP_FRACTION`` of the metatarsal ahead of the ball along the
foot's heading (``SHOE_TIP_FRACTION`` in shoes: the frame Functions take it as the
fourth number of ``sole``).  The toes are not a segment of the model: a force on them
reaches the foot through the ball, with the moment of its lever arm, so the
tip is a point of the foot body like the sole points.  With it the centre of
pressure can move from the ball to the toes (a push-off needs it: two balls
alone lie on one line and cannot resist a moment about it).
Their generalized forces are ``J^T f`` with ``J`` the Jacobian of the
application point as a body-fixed point, so they are power-conjugate to the
``tau`` of ``solvers.dynamics`` (checked in the tests against
``dynamics.contact_jacobian``).

Per-frame outputs:

``proj`` (2 x 18)   image positions of the 18 points (px);
``u`` (31)          joint torques ``tau - J^T f`` of the actuated dofs (N m);
``root`` (6)        root rows ``tau - J^T f`` in units of ``m g`` (zero when
                    the contacts and gravity explain the motion);
``P`` (3 x 18)      world points (m).

``frame_functions`` returns the value Function and the one with the
Jacobians (dense, with respect to ``z``) the Gauss-Newton oracle needs.

How they run (:func:`frame_mode`): compiled C from the ``videomocap_frames``
package when it is installed and was built from these sources (the Linux
extension carries it: ``shipped_frames``), else casadi's virtual machine.
``VIDEOMOCAP_COMPILE=0`` forces the virtual machine; ``VIDEOMOCAP_COMPILE=1``
(or ``-O0``..``-O3``) compiles the Jacobian and value Functions once per
machine into the cache folder and loads them instead (:func:`compiled_function`;
the Jacobians of 20 frames on 2 threads measured 1.8 against 6.5 ms at
``-O1``, 33 s to compile).  Without a compiler, or when compiling fails, the
virtual machine is used (with a ``RuntimeWarning``).
"""

import os
from functools import lru_cache

import numpy as np

from .. import names
from ..skeleton import kinematics
from ..skeleton import rotations as rot
from ..skeleton.definition import N_DOFS, N_ROOT_DOFS
from . import dynamics_link

N_FOOT = len(names.FOOT_CONTACT_POINTS)
# application points: the four sole points, then the toe tips of the two balls
APPLY_POINTS = names.FOOT_CONTACT_POINTS + ("tip.L", "tip.R")
N_APPLY = len(APPLY_POINTS)
TIP_OF = {"tip.L": "toe.L", "tip.R": "toe.R"}
# toe tip ahead of the ball of the foot, as a fraction of the metatarsal length
TOE_TIP_FRACTION = 0.35
# the same for a foot in shoes (the capture's footwear_lift_m): a shoe pushes off at its
# front, farther ahead; the recorded shod runner's centre of pressure at push-off lies 7-13
# cm ahead of the ball (docs/design/interpolation.md, "Session 28: a shoe pushes off at its
# front")
SHOE_TIP_FRACTION = 0.7
# a ball rolls up about its toe tip to at most this fraction of their distance (the
# interpolation's rows hold a rolling ball under it); the tip's reach stops shrinking at
# ROLL_CAP, above that, so that the formula is smooth where those rows hold the ball
ROLL_TOP = 0.95
ROLL_CAP = 0.98
# a ball's lift above its rest counts from zero smoothly (a quadratic over this many metres):
# a held ball sits at its rest, where a kink would flip the Jacobian between iterations
# (measured: table 1's walk, seed 1, did not converge)
LIFT_SMOOTH_M = 0.005


def ball_lift(d):
    """Smooth lift (m) of a ball ``d`` m above its rest, and its derivative (numpy): 0 below
    the rest, ``d^2 / (2 s)`` up to ``s = LIFT_SMOOTH_M``, ``d - s / 2`` above."""
    d = np.asarray(d, float)
    s = LIFT_SMOOTH_M
    value = np.where(d <= 0, 0.0, np.where(d < s, d * d / (2 * s), d - s / 2))
    slope = np.where(d <= 0, 0.0, np.where(d < s, d / s, 1.0))
    return value, slope


N_BASIS = 4
N_CAM = 15
N_ACT = N_DOFS - N_ROOT_DOFS
_FOOT_BODY = {p: "metatarsal" + p[-2:] for p in names.FOOT_CONTACT_POINTS}


def tip_position(P_toe, P_ankle, lengths, side, sole_toe, rest=None, fraction=TOE_TIP_FRACTION):
    """World position(s) of a toe tip on the ground (numpy): ``P_*`` (..., 3).

    ``sole_toe``: the ball's sole height; ``rest``: the height it rests at (default
    ``sole_toe``); ``fraction``: the tip's reach ahead of the ball as a fraction of the
    metatarsal (``TOE_TIP_FRACTION``, ``SHOE_TIP_FRACTION`` in shoes).  The tip is on the
    floor under the rest, ``rest - sole_toe``: a ball at its rest puts it ``reach`` ahead
    and ``sole_toe`` down; lifted above it (the foot
    rolled onto its toes) nearer below the ball, the reach shrinking as if the tip stayed
    ``sqrt(reach^2 + sole_toe^2)`` from the ball (the lift counted smoothly from the rest,
    :func:`ball_lift`, and up to ``ROLL_CAP`` of that distance)."""
    P_toe = np.asarray(P_toe, float)
    rest = sole_toe if rest is None else rest
    h = np.asarray(P_toe - P_ankle, float)[..., :2]
    h = h / np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-9)
    reach = fraction * np.asarray(lengths)[names.BONE_INDEX["metatarsal" + side]]
    radius = np.sqrt(reach ** 2 + sole_toe ** 2)
    g = np.minimum(sole_toe + ball_lift(P_toe[..., 2] - rest)[0], ROLL_CAP * radius)
    out = np.array(P_toe, float, copy=True)
    out[..., :2] += np.sqrt(radius ** 2 - g ** 2)[..., None] * h
    out[..., 2] = rest - sole_toe
    return out


def friction_basis(mu):
    """The four friction-cone basis vectors as columns (3, 4)."""
    return np.array([[mu, -mu, 0.0, 0.0], [0.0, 0.0, mu, -mu], [1.0, 1.0, 1.0, 1.0]])


def camera_vector(R, t, f, c):
    """Pack a pinhole camera as the 15 numbers the frame functions take."""
    return np.concatenate([np.asarray(R, float).reshape(9), np.asarray(t, float).reshape(3),
                           [float(f)], np.asarray(c, float).reshape(2)])


def n_local(n_fixed):
    """Size of a frame's local variable vector ``z``."""
    return 3 * N_DOFS + N_APPLY * N_BASIS + 3 * n_fixed


class FrameFunctions(tuple):
    """``(values, jacobians, patterns)``: see :func:`frame_functions`."""

    def __new__(cls, values, jacobians, patterns):
        return super().__new__(cls, (values, jacobians, patterns))

    values = property(lambda self: self[0])
    jacobians = property(lambda self: self[1])
    patterns = property(lambda self: self[2])


# Building the Jacobian Function takes about a second; loading a serialized
# copy a tenth of that.  The cache key covers every source file the
# expressions come from and the casadi version.
_SOURCES = ("interpolation/framemodel.py", "interpolation/dynamics_link.py", "dynamics/rnea.py",
            "dynamics/casadi_model.py", "dynamics/model.py", "skeleton/kinematics.py",
            "skeleton/rotations.py", "skeleton/definition.py", "names.py")


def cache_dir():
    """Folder of the serialized Functions, or None when caching is off.

    ``VIDEOMOCAP_CACHE_DIR`` (empty: off), else ``$XDG_CACHE_HOME/videomocap``
    (default ``~/.cache/videomocap``).
    """
    import os
    d = os.environ.get("VIDEOMOCAP_CACHE_DIR")
    if d is None:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        d = os.path.join(base, "videomocap")
    return d or None


def _cache_key():
    import hashlib
    import os

    import casadi
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha256(casadi.__version__.encode())
    for rel in _SOURCES:
        try:
            with open(os.path.join(root, rel), "rb") as f:
                h.update(f.read())
        except OSError:
            h.update(rel.encode())
    return h.hexdigest()[:16]


def _cached(name, build):
    """``build()`` -> dict of casadi Functions and arrays, through the disk cache."""
    import os
    import tempfile

    import casadi as ca
    folder = cache_dir()
    path = None if folder is None else os.path.join(folder, f"{name}-{_cache_key()}")
    if path is not None:
        try:
            meta = np.load(path + ".npz")
            out = {k: ca.Function.load(path + f".{k}.casadi") for k in meta["functions"]}
            out.update({k: meta[k] for k in meta.files if k != "functions"})
            return out
        except Exception:
            pass
    out = build()
    if path is not None:
        try:
            os.makedirs(folder, exist_ok=True)
            funcs = [k for k, v in out.items() if isinstance(v, ca.Function)]
            for k in funcs:
                fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
                os.close(fd)
                out[k].save(tmp)
                os.replace(tmp, path + f".{k}.casadi")
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".npz")
            os.close(fd)
            np.savez(tmp, functions=np.array(funcs), **{k: v for k, v in out.items() if k not in funcs})
            os.replace(tmp, path + ".npz")       # last: marks the entry complete
        except Exception:
            pass
    return out


def compile_flags():
    """Optimisation flag asked for by ``VIDEOMOCAP_COMPILE`` ("1" -> "-O1"), or None (off)."""
    import os
    v = os.environ.get("VIDEOMOCAP_COMPILE", "").strip()
    if v in ("", "0"):
        return None
    if v in ("-O0", "-O1", "-O2", "-O3"):
        return v
    return "-O1"


def compiled_function(fn, tag, flags="-O1", compiler=None):
    """``fn`` as generated C code compiled into a shared library, loaded with ``casadi.external``.

    The library is kept in :func:`cache_dir` (keyed like the serialized
    Functions, plus the flags) and built only when missing.

    Parameters
    ----------
    fn : casadi.Function
    tag : str
        Name of the cache entry.
    flags : str
        Optimisation flag for the compiler.
    compiler : str, optional
        Default: ``$CC``, else ``cc``.

    Returns
    -------
    casadi.Function
        Same inputs and outputs as ``fn``.

    Raises
    ------
    RuntimeError
        No compiler, or compiling failed (the message says which).
    """
    import os
    import tempfile

    import casadi as ca
    folder = cache_dir() or tempfile.gettempdir()
    path = os.path.join(folder, f"{tag}-{_cache_key()}{flags.replace('-', '_')}.so")
    if not os.path.exists(path):
        os.makedirs(folder, exist_ok=True)
        try:
            compile_into(fn, path, flags, compiler)
        except RuntimeError as e:
            hint = "; unset it or set CC" if "no C compiler" in str(e) else ""
            raise RuntimeError(f"VIDEOMOCAP_COMPILE: {e}{hint}") from None
    return ca.external(fn.name(), path)


def compile_into(fn, path, flags="-O1", compiler=None):
    """Generate ``fn``'s C code and compile it into the shared library ``path`` (atomically).

    Raises
    ------
    RuntimeError
        No compiler, or compiling failed (the message says which).
    """
    import os
    import shutil
    import subprocess
    import tempfile

    import casadi as ca
    cc = compiler or os.environ.get("CC") or "cc"
    if shutil.which(cc) is None:
        raise RuntimeError(f"no C compiler {cc!r} on the PATH")
    name = fn.name()
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fn)
        cg.generate(tmp + os.sep)
        so = os.path.join(tmp, f"{name}.so")
        # -lm: the library names the libm it needs (sin, cos, sqrt) instead of borrowing
        # the host process's
        run = subprocess.run([cc, flags, "-shared", "-fPIC", "-o", so, os.path.join(tmp, f"{name}.c"), "-lm"],
                             capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"{cc} failed on {name}: {run.stderr.strip()[:200]}")
        os.replace(so, path)                 # atomic: a half-written library is never loaded


_THREADS = None


def set_map_threads(n):
    """Threads the frame Functions mapped over a segment's frames may use in this process.

    ``None`` (the default) means every core this process may run on, at most 8.  A
    pool's workers set 1, or their share of the cores, so that the pool does not
    ask for more threads than there are cores.
    """
    global _THREADS
    if n is not None and int(n) < 1:
        raise ValueError(f"map threads: expected a positive count or None, got {n!r}")
    _THREADS = None if n is None else int(n)


def map_threads():
    """The thread count of :func:`set_map_threads` (resolved: a positive int)."""
    if _THREADS is not None:
        return _THREADS
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return max(1, min(8, cores))


def mapped(fn, n, reduce_in=(), threads=True):
    """``fn`` mapped over ``n`` frames, on :func:`map_threads` threads if ``threads``.

    ``reduce_in``: inputs shared by all frames (not repeated per frame).  The frames
    are independent, so threads split them.  Worth it for heavy Functions only
    (casadi starts the threads at every call): measured in a 21-frame drag re-solve
    on 2 cores, the Jacobians took 7.0-8.6 against 11.2-12.1 ms serial, the values
    2.0 against 0.95 ms.
    """
    k = min(map_threads(), n) if threads else 1
    return _mapped(fn, n, tuple(reduce_in), k)


@lru_cache(maxsize=256)
def _mapped(fn, n, reduce_in, k):
    # kept per (Function, frames, threads): a thread map costs 2 ms to build, and the
    # segments of a clip (its refitted second pass, a re-solve) come back with the same
    # lengths; each Buffered caller takes its own memory of the shared Function
    if k > 1:
        return fn.map(f"{fn.name()}_map", "thread", n, list(reduce_in), [], {"max_num_threads": k})
    return fn.map(f"{fn.name()}_map", "serial", n, list(reduce_in), [])


class Buffered:
    """A casadi Function evaluated into fixed numpy buffers: no conversions per call.

    ``args[i]`` / ``out[i]`` are the inputs and outputs, flat in casadi's (column-major)
    order; :meth:`set` fills an input once (a constant), a call fills the ones it is
    given from the first and evaluates.  Through ``Function.__call__`` the conversions
    are most of a small Function's time (the re-simulation's one-frame step: 0.35
    against 0.15 ms).
    """

    def __init__(self, fn):
        self.fn = fn
        self.buf, self.trigger = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.out = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, o in enumerate(self.out):
            self.buf.set_res(i, memoryview(o))

    def set(self, i, value):
        """Fill input ``i`` (checked against its size)."""
        a = np.ravel(np.asarray(value, float), order="F")
        if a.size != self.args[i].size:
            raise ValueError(f"{self.fn.name()} input {i}: {a.size} values, expected {self.args[i].size}")
        self.args[i][:] = a

    def __call__(self, *args):
        for i, v in enumerate(args):
            self.args[i][:] = np.ravel(np.asarray(v, float), order="F")
        self.trigger()
        return self.out


@lru_cache(maxsize=None)
def frame_functions(fixed_points=()):
    """Build (once per process) the frame Functions for a set of fixed-contact points.

    Parameters
    ----------
    fixed_points : tuple of str
        Points carrying a fixed-contact force, in the order of ``ffix``'s columns.

    Returns
    -------
    values : casadi.Function
        ``(z, lengths, params, sole[4], mu, mg, cam[15]) -> (proj, u, root, P)``;
        ``sole``: the heel's and the ball's sole heights, the height the balls rest at
        (m) and the toe tip's reach (a fraction of the metatarsal).
    jacobians : casadi.Function
        Same inputs ``-> (proj, u, root, P, J_proj (36 x 37), J_u (31 x nz),
        J_root (6 x nz), J_P (54 x 37))``; the projection and point Jacobians
        are with respect to ``q`` only.  All outputs dense.
    patterns : dict of str to ndarray of bool
        Structural non-zeros of the four Jacobians.
    """
    fixed_points = tuple(fixed_points)
    tag, out = _vm_functions(fixed_points)
    patterns = {k[len("pattern_"):]: np.asarray(v, bool) for k, v in out.items() if k.startswith("pattern_")}
    vm = {"values": out["values"], "jacobians": out["jacobians"]}
    fns, mode, warning = vm, "virtual machine", None
    flags = compile_flags()
    if flags is not None:
        try:
            fns = {k: compiled_function(f, f"{tag}-{k}", flags) for k, f in vm.items()}
            mode = f"compiled on this machine ({flags})"
        except Exception as e:             # any failure: the virtual machine still works
            import warnings
            warnings.warn(f"{e}; using casadi's virtual machine", RuntimeWarning, stacklevel=2)
    elif os.environ.get("VIDEOMOCAP_COMPILE", "").strip() != "0":
        import casadi as ca

        from . import shipped_frames
        paths, reason, installed = shipped_frames.find(tag, _cache_key())
        if paths is not None:
            try:
                loaded = {k: ca.external(f.name(), paths[k]) for k, f in vm.items()}
                bad = [k for k in vm if not _agree(vm[k], loaded[k])]
                if bad:
                    reason = (f"{shipped_frames.PACKAGE}'s {bad[0]} disagree with the model: "
                              f"{shipped_frames.REINSTALL}")
                else:
                    fns, mode = loaded, "compiled with the extension"
            except Exception as e:         # a library this system cannot load
                reason = f"{shipped_frames.PACKAGE} did not load ({e}): {shipped_frames.REINSTALL}"
        if fns is vm:
            mode = f"virtual machine ({reason})"
            warning = reason if installed else None
    _MODES[fixed_points] = (mode, warning)
    return FrameFunctions(fns["values"], fns["jacobians"], patterns)


# fixed points -> (how frame_functions evaluates, the user's warning or None)
_MODES = {}


def _agree(vm, compiled, rtol=1e-9):
    """Whether ``compiled`` gives ``vm``'s outputs at one fixed, generic input (a library
    built from other code, or damaged, is caught here once per process: about 5 ms)."""
    rng = np.random.default_rng(20261213)
    args = []
    for i in range(vm.n_in()):
        a = rng.uniform(0.2, 1.2, vm.size_in(i))
        if vm.name_in(i) == "cam":           # a camera in front of the body: R = I, t_z = 5 m
            a = camera_vector(np.eye(3), [0.1, -0.2, 5.0], 900.0, [320.0, 240.0])
        args.append(a)
    if compiled.n_in() != vm.n_in() or compiled.n_out() != vm.n_out():
        return False
    try:
        for x, y in zip(vm(*args), compiled(*args)):
            x, y = np.asarray(x, float), np.asarray(y, float)
            if x.shape != y.shape or not np.all(np.abs(x - y) <= rtol * (1.0 + np.abs(x))):
                return False
    except Exception:                        # noqa: BLE001 (a failing library is not used)
        return False
    return True


def frame_mode(fixed_points=()):
    """How :func:`frame_functions` evaluates (for diagnostics): "compiled with the extension",
    "compiled on this machine (-O1)" or "virtual machine (why)"."""
    frame_functions(tuple(fixed_points))
    return _MODES[tuple(fixed_points)][0]


def frame_warning(fixed_points=()):
    """Why the compiled frame Functions installed with the extension are not used and what
    to do, or None (used, or none installed: Windows, macOS, fixed contacts)."""
    frame_functions(tuple(fixed_points))
    return _MODES[tuple(fixed_points)][1]


@lru_cache(maxsize=None)
def _vm_functions(fixed_points):
    """(cache tag, dict of the SX Functions and patterns): callable on symbols too."""
    tag = "frame-" + ("_".join(p.replace(".", "") for p in fixed_points) or "none")
    return tag, _cached(tag, lambda: _build_frame_functions(fixed_points))


def _build_frame_functions(fixed_points):
    import casadi as ca

    nf = len(fixed_points)
    nz = n_local(nf)
    ops = rot.CasadiOps()
    z = ca.SX.sym("z", nz)
    q, qd, qdd = z[:N_DOFS], z[N_DOFS:2 * N_DOFS], z[2 * N_DOFS:3 * N_DOFS]
    o = 3 * N_DOFS
    beta = ca.reshape(z[o:o + N_APPLY * N_BASIS], N_BASIS, N_APPLY)
    ffix = ca.reshape(z[o + N_APPLY * N_BASIS:], 3, nf) if nf else ca.SX(3, 0)
    L = ca.SX.sym("lengths", len(names.BONES))
    prm = ca.SX.sym("params", dynamics_link.n_params())
    sole = ca.SX.sym("sole", 4)
    mu = ca.SX.sym("mu")
    mg = ca.SX.sym("mg")
    cam = ca.SX.sym("cam", N_CAM)

    pts, orient = kinematics.forward_kinematics_generic(
        ops, [q[i] for i in range(N_DOFS)], [L[i] for i in range(len(names.BONES))])
    P = ca.horzcat(*[pts[p] for p in names.POINTS])

    # ground forces at body-fixed sole points: s = p + R_foot r, r frozen at this pose
    D = ca.vertcat(ca.horzcat(mu, -mu, 0, 0), ca.horzcat(0, 0, mu, -mu), ca.horzcat(1, 1, 1, 1))
    r_loc = ca.SX.sym("r_loc", 3, N_APPLY)
    S, Fg, r_val = [], [], []
    for k, p in enumerate(APPLY_POINTS):
        joint = TIP_OF.get(p, p)
        R_foot = orient[_FOOT_BODY[joint]]
        h = sole[0] if joint.startswith("ankle") else sole[1]
        offset = ca.vertcat(0, 0, -h)
        if p in TIP_OF:
            side = p[-2:]
            heading = (pts["toe" + side] - pts["ankle" + side])[:2]
            heading = heading / ca.sqrt(ca.sumsqr(heading) + 1e-12)
            reach = sole[3] * L[names.BONE_INDEX["metatarsal" + side]]
            # the tip (tip_position's twin): reach ahead and h down from a ball at its rest
            # (sole[2]); lifted above it (rolled onto its toes at a take-off,
            # oracle.Oracle.toe_roll) nearer below the ball, on the same floor
            radius = ca.sqrt(reach ** 2 + h ** 2)
            d = pts[joint][2] - sole[2]
            lift = ca.if_else(d <= 0, 0, ca.if_else(d < LIFT_SMOOTH_M, d * d / (2 * LIFT_SMOOTH_M),
                                                     d - LIFT_SMOOTH_M / 2))
            g = ca.fmin(h + lift, ROLL_CAP * radius)
            # down to the floor under the rest exactly; the reach shrinks with the smooth lift
            offset = ca.vertcat(ca.sqrt(radius ** 2 - g ** 2) * heading, -(h + d))
        S.append(pts[joint] + ca.mtimes(R_foot, r_loc[:, k]))
        Fg.append(mg * ca.mtimes(D, beta[:, k]))
        r_val.append(ca.mtimes(R_foot.T, offset))
    S, Fg = ca.vertcat(*S), ca.vertcat(*Fg)
    tau_ext = ca.jtimes(S, q, Fg, True)
    tau_ext = ca.substitute(tau_ext, ca.vec(r_loc), ca.vertcat(*r_val))
    if nf:
        Pf = ca.vertcat(*[pts[p] for p in fixed_points])
        tau_ext = tau_ext + ca.jtimes(Pf, q, mg * ca.vec(ffix), True)

    tau = dynamics_link.inverse_dynamics_function()(q, qd, qdd, L, prm)
    res = tau - tau_ext
    u = res[N_ROOT_DOFS:]
    root = res[:N_ROOT_DOFS] / mg

    Rc = ca.reshape(cam[:9], 3, 3).T          # row-major in the vector
    Xc = ca.mtimes(Rc, P) + ca.repmat(cam[9:12], 1, len(names.POINTS))
    proj = ca.vertcat(cam[12] * Xc[0, :] / Xc[2, :] + cam[13],
                      cam[12] * Xc[1, :] / Xc[2, :] + cam[14])

    ins = [z, L, prm, sole, mu, mg, cam]
    in_names = ["z", "lengths", "params", "sole", "mu", "mg", "cam"]
    outs = [ca.densify(o) for o in (ca.vec(proj), u, root, ca.vec(P))]
    out_names = ["proj", "u", "root", "P"]
    opts = {"cse": True}
    values = ca.Function("frame_values", ins, outs, in_names, out_names, opts)
    jac = {"J_proj": ca.jacobian(ca.vec(proj), q), "J_u": ca.jacobian(u, z),
           "J_root": ca.jacobian(root, z), "J_P": ca.jacobian(ca.vec(P), q)}
    patterns = {k: np.asarray(ca.DM(v.sparsity(), 1.0)) != 0 for k, v in jac.items()}
    jacobians = ca.Function("frame_jacobians", ins, outs + [ca.densify(v) for v in jac.values()],
                            in_names, out_names + list(jac), opts)
    out = {"values": values, "jacobians": jacobians}
    out.update({"pattern_" + k: v for k, v in patterns.items()})
    return out


@lru_cache(maxsize=None)
def contact_hessian_function():
    """``(q, lengths, lam[54]) -> d^2 (lam . vec(P)) / dq^2`` (37 x 37, dense)."""
    import casadi as ca

    ops = rot.CasadiOps()
    q = ca.SX.sym("q", N_DOFS)
    L = ca.SX.sym("lengths", len(names.BONES))
    lam = ca.SX.sym("lam", 3 * len(names.POINTS))
    pts, _ = kinematics.forward_kinematics_generic(
        ops, [q[i] for i in range(N_DOFS)], [L[i] for i in range(len(names.BONES))])
    P = ca.vec(ca.horzcat(*[pts[p] for p in names.POINTS]))
    H = ca.densify(ca.hessian(ca.dot(lam, P), q)[0])
    return ca.Function("contact_hessian", [q, L, lam], [H], ["q", "lengths", "lam"], ["H"],
                       {"cse": True})


@lru_cache(maxsize=None)
def physics_hessian_function(fixed_points=(), which="both"):
    """``(z, consts..., cam, lam[6], w) -> d^2 (w |u|^2 + lam . root) / dz^2`` (dense).

    ``which``: ``"both"``, ``"torque"`` (``w |u|^2`` only) or ``"root"``.
    """
    import casadi as ca

    values = _vm_functions(tuple(fixed_points))[1]["values"]     # SX-callable, never compiled
    nz = n_local(len(fixed_points))
    z = ca.SX.sym("z", nz)
    L = ca.SX.sym("lengths", len(names.BONES))
    prm = ca.SX.sym("params", dynamics_link.n_params())
    sole = ca.SX.sym("sole", 4)
    mu = ca.SX.sym("mu")
    mg = ca.SX.sym("mg")
    cam = ca.SX.sym("cam", N_CAM)
    lam = ca.SX.sym("lam", 6)
    w = ca.SX.sym("w")
    _, u, root, _ = values(z, L, prm, sole, mu, mg, cam)
    e = 0
    if which in ("both", "torque"):
        e = e + w * ca.sumsqr(u)
    if which in ("both", "root"):
        e = e + ca.dot(lam, root)
    H = ca.densify(ca.hessian(e, z)[0])
    return ca.Function("physics_hessian", [z, L, prm, sole, mu, mg, cam, lam, w], [H], {"cse": True})
