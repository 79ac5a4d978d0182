"""One actor's keyframe solve: the steps of paper §4 in order.

:func:`solve_problem` takes a :class:`~.problem.KeyframeProblem` and returns a
:class:`KeyframeSolution` (arrays, diagnostics); :mod:`.pipeline` turns that
into the result document.  Kept apart so tests and benchmarks can run the
numerics without documents.
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .. import names
from ..skeleton.definition import N_DOFS
from ..blas_threads import single_blas_thread
from ..video_metadata import equivalent_from_focal_px, focal_px_from_equivalent
from .camera import CameraModel, static_rotation
from .energy import (DEFAULT_GROUP_LENGTHS, HEIGHT_GROUPS, SOLE_DEFAULT, Energy, Weights, sole_centre,
                     standing_height_groups)
from .fit import fit_skeleton, held_focal_bounds, initial_q, refine_focal
from .pose_prior import pose_prior
from .problem import BONE_GROUP, HINT_CHILD_FARTHER, HINT_CHILD_NEARER, HINT_NONE, HINT_PARALLEL
from .signfree import normalized_rays, pair_depth_factors, solve_sign_free
from .signs import build_points, choose_signs, search_depths
from .world import camera_to_world, fit_ground

__all__ = ["KeyframeSolution", "solve_problem", "focal_guess", "scale_setup"]

_P = names.POINT_INDEX
# standing height of the default proportions with the default heel (m)
DEFAULT_STANDING_HEIGHT = standing_height_groups(DEFAULT_GROUP_LENGTHS, SOLE_DEFAULT[0])
FOCAL_WARN_REL = 0.05     # warn when the focal length is known to worse than this
FOCAL_BAD_REL = 0.25      # ... and call it unobservable above this
SCALE_WARN_REL = 0.05
# The images measure the heel's sole when its posterior standard deviation is below this
# share of the sole prior's; on every benchmark recording it is 1.0-1.5 (not measured).
SOLE_MEASURED_SHARE = 0.8
# Warn when one prior sigma of sole (Weights.sole) moves the contacts farther than this
# along their rays (m): the Rajagopal runner, 11 m from a camera 1.2 m up, 14 cm
# (26 cm of key-pose error in shoes 3 cm above the default); the benchmarks' other
# scenes 5-8 cm.
SOLE_WARN_DEPTH_M = 0.10
IMAGE_NOISE_PX = 2.0       # annotation noise assumed by the depth likelihood
MARGIN_ITERATIONS = 10    # steps of step 2 with the hints' margin, after those with their signs only
# A keyframe whose solved pose misses its annotated points by more than this
# many times their precision (and MISS_MIN_PX), rms, is reported.
MISS_FACTOR = 3.0
MISS_MIN_PX = 5.0
GROUND_ROUNDS = 1          # unknown static camera: depth search and sweep again on the fitted ground (docs/design/keyframes.md, "Session 16")
FIT_ITERATIONS = 40        # Levenberg-Marquardt steps of step 2 (docs/design/keyframes.md, "Solver and speed", "Session 17")
FIT_BACKTRACK = False      # halve a rejected step before raising the damping (docs/design/keyframes.md)
# Levenberg-Marquardt steps of each held-focal solve of the focal search (exact points only:
# `_searches_focal`).  At 40 a random scene's toe stopped 3.2 mm along its ray on an AMD host
# (its image exact to 1e-6 px: a slow direction), 0.03 mm at 80 (session 24).
FOCAL_INNER_ITERATIONS = 80


@dataclass
class KeyframeSolution:
    """What the keyframe solve found for one actor.

    Attributes
    ----------
    frames : ndarray (K,)
    q : ndarray (K, N_DOFS)
    points : ndarray (K, 18, 3)
        World points of the skeleton model at ``q`` (m).
    lengths : ndarray (17,)
    soles : ndarray (2,)
        Heel (below the ankle) and ball (below the toe) sole heights (m).
    focal : ndarray (K,)
    R, t : ndarray (K, 3, 3), (K, 3)
        World-to-camera poses used (estimated for an unknown static camera).
    reprojection_px : ndarray (K, 18)
        NaN where not annotated.
    diagnostics : dict
    """

    frames: np.ndarray
    q: np.ndarray
    points: np.ndarray
    lengths: np.ndarray
    soles: np.ndarray
    focal: np.ndarray
    R: np.ndarray
    t: np.ndarray
    reprojection_px: np.ndarray
    diagnostics: dict = field(default_factory=dict)


def focal_guess(problem):
    """First guess of an unknown focal length (pixels): the lens the video file states
    (``problem.lens``, its 35 mm equivalent), else a normal lens (about 40 mm full-frame)."""
    lens = problem.lens
    if lens.equivalent_mm is not None:
        return focal_px_from_equivalent(lens.equivalent_mm, *problem.image_size)
    return 1.1 * float(max(problem.image_size))


def focal_source(problem):
    """Where an unknown focal length's first guess came from, in a sentence."""
    lens = problem.lens
    if lens.equivalent_mm is not None:
        who = lens.describe()
        return (f"the video's stated lens: a {lens.equivalent_mm:g} mm equivalent ({lens.source}"
                + (f"; {who}" if who else "") + ")")
    return ("a normal lens, 1.1 x the image's larger side (about 40 mm in full-frame terms)"
            + (f"; {lens.note}" if lens.note else ""))


def scale_setup(problem):
    """How the metric scale is fixed.

    Returns
    -------
    log_scale0 : float
        Centre of the prior on the log scale of the anthropometric lengths.
    sigma : float
        Its width: loose when the data fix the scale, tight when nothing does.
    source : str
        For the diagnostics.
    observable : bool
    """
    if problem.height_m is not None:
        return float(np.log(problem.height_m / DEFAULT_STANDING_HEIGHT)), 0.3, "height_m", True
    if problem.known_pose and problem.ground:
        return 0.0, 0.3, "ground contacts seen by the known camera", True
    if problem.known_pose and problem.moving and problem.stationary:
        return 0.0, 0.3, "stationary contacts seen by the moving camera", True
    why = ("no height_m and the camera pose is unknown" if not problem.known_pose else
           "no height_m and no ground contact at any keyframe")
    return 0.0, 1e-3, (f"default adult proportions (standing height "
                       f"{DEFAULT_STANDING_HEIGHT:.2f} m): {why}"), False


def _ground_scorer(problem, R, t, sigma=0.01):
    """Score of camera-frame candidate poses against the ground contacts (see signs)."""
    K = problem.K
    G = np.full((K, len(names.POINTS)), np.nan)
    soles = None

    def set_soles(s):
        nonlocal soles
        soles = np.asarray(s, float)
        G[:] = np.nan
        for c in problem.ground:
            G[c.keys, c.point] = soles[c.sole]

    def fn(Xc, keys):
        Rk, tk = R[keys], t[keys]
        z = np.einsum("ba,bja->bj", Rk[:, :, 2], Xc - tk[:, None, :])
        g = G[keys]
        m = np.isfinite(g)
        return np.sum(np.where(m, ((z - np.where(m, g, 0.0)) / sigma) ** 2, 0.0), axis=1)

    fn.set_soles = set_soles
    if not problem.ground:
        return None
    return fn


def _to_world(Xc, R, t):
    return np.einsum("kba,kjb->kja", R, Xc - t[:, None, :])


def _std_of(A, combos, sigma2):
    """Gauss-Newton standard deviations ``{name: std}`` of linear combinations of the unknowns.

    Parameters
    ----------
    A : ndarray (n, n)
        ``J^T J`` at the solution.
    combos : dict of str to ndarray (n,)
        Gradient of each quantity with respect to the unknowns.
    sigma2 : float
        Variance of a unit residual.
    """
    if not combos:
        return {}
    n = A.shape[0]
    E = np.stack(list(combos.values()), axis=1)
    try:
        V = np.linalg.solve(A + np.eye(n) * 1e-12 * np.abs(np.diag(A)).max(), E)
    except np.linalg.LinAlgError:
        return {k: np.inf for k in combos}
    return {k: float(np.sqrt(max(float(E[:, i] @ V[:, i]), 0.0) * sigma2)) for i, k in enumerate(combos)}


def _hinted_start(rays, obs, Z, L17, hints, signs, pm):
    """The chosen poses with every depth hint's sign kept (see ``build_points(honour_hints=True)``)."""
    return build_points(rays, obs, Z, L17, hints, signs, pm, honour_hints=True)[0]


def _first_signs(rays, obs, Z, L17, hints, scorer, previous, pm, noise, exact):
    """The signs the depth search starts from: one sweep, or an earlier round's signs.

    With noisy points, sweeping again over an earlier round's signs cost two of
    the eight sign sweeps of an unknown camera and bought nothing: without it
    ``benchmarks/keyframes.py --quick --seeds 10`` gave 4.02 / 4.96 cm (known /
    unknown camera) against 4.05 / 5.02, and 36 settings of 6 seeds (1, 2, 4 px;
    6 and 10 keyframes) 5.24 / 5.98 against 5.25 / 5.97 cm (docs/design/keyframes.md,
    "Session 8").  Exact points keep the sweep: on the second round's root
    depths it puts a nearly level foot of an exact-recovery scene on the right
    side (3 mm off without it).
    """
    if previous is not None and not exact:
        return previous
    return choose_signs(rays, obs, Z, L17, hints, scorer, sweeps=1, previous=previous,
                        parallel_m=pm, noise=noise).signs


def _initial_poses(problem, w, rays, Z, L17, soles0, f0, cam, previous=None):
    """Signs, root depths and world poses of the first guess (after step 1).

    One sweep of sign choice, the depth search, another sweep (a second
    sweep before the search changed nothing measurable); for an unknown
    camera the ground plane is then fitted and the search and sweep repeated
    with it.  ``previous``: the signs of an earlier round, which the depth
    search then starts from (see :func:`_first_signs`).
    """
    obs, hints, K = problem.observed, problem.hints, problem.K
    pm = w.parallel_m
    noise = IMAGE_NOISE_PX / float(f0)
    exact = not float(problem.annotation_sigma_px) > 0
    ground_info = None
    if problem.known_pose:
        R, t = problem.R, problem.t
        scorer = _ground_scorer(problem, R, t)
        if scorer is not None:
            scorer.set_soles(soles0)
        signs = _first_signs(rays, obs, Z, L17, hints, scorer, previous, pm, noise, exact)
        Z = search_depths(rays, obs, Z, L17, hints, signs, scorer, noise, pm)
        choice = choose_signs(rays, obs, Z, L17, hints, scorer, sweeps=1, previous=signs,
                              parallel_m=pm, noise=noise)
        choice.points = _hinted_start(rays, obs, Z, L17, hints, choice.signs, pm)
        Xw = _to_world(choice.points, R, t)
        cam_params = [np.log(f0)] if cam.free_focal else []
    else:
        signs = _first_signs(rays, obs, Z, L17, hints, None, previous, pm, noise, exact)
        Z = search_depths(rays, obs, Z, L17, hints, signs, None, noise, pm)
        choice = choose_signs(rays, obs, Z, L17, hints, None, sweeps=1, previous=signs,
                              parallel_m=pm, noise=noise)
        gf = fit_ground(problem, choice.points, soles0)
        for _ in range(GROUND_ROUNDS if problem.ground else 0):
            Rs = static_rotation(gf.tilt, gf.roll)
            C = np.array([0.0, 0.0, gf.h])
            R = np.broadcast_to(Rs, (K, 3, 3))
            t = np.broadcast_to(-Rs @ C, (K, 3))
            scorer = _ground_scorer(problem, R, t)
            scorer.set_soles(soles0)
            Z = search_depths(rays, obs, Z, L17, hints, choice.signs, scorer, noise, pm)
            choice = choose_signs(rays, obs, Z, L17, hints, scorer, sweeps=1, previous=choice.signs,
                                  parallel_m=pm, noise=noise)
            gf = fit_ground(problem, choice.points, soles0)
        ground_info = gf
        choice.points = _hinted_start(rays, obs, Z, L17, hints, choice.signs, pm)
        Xw = camera_to_world(choice.points, gf.tilt, gf.roll, gf.h)
        cam_params = ([np.log(f0)] if cam.free_focal else []) + [gf.tilt, gf.roll, gf.h]
    return choice, Xw, cam_params, ground_info


def solve_problem(problem, weights=None, log=None):
    """Solve one actor's keyframe problem.

    Parameters
    ----------
    problem : KeyframeProblem
    weights : Weights, optional
    log : solvers.log.Log, optional
        For progress and cancellation.

    Returns
    -------
    KeyframeSolution
    """
    with single_blas_thread():
        sol = _solve(problem, weights, log)
        if not _searches_focal(problem):
            return sol
        # The first pass chose the depth signs and the start of step 2 with the
        # focal length's first guess (10-30 % off): its poses can sit in another
        # basin near the right focal length (a tibia on the other root of its
        # ray, on its hint's side).  A second pass from the first one's focal
        # length is the known-focal solve, then the search again.
        again = _solve(problem, weights, log, f_start=float(sol.focal[0]))
        first_s = sol.diagnostics["timings_s"]["total"]
        best = again if again.diagnostics.pop("_cost") <= sol.diagnostics.pop("_cost") else sol
        best.diagnostics["timings_s"]["total"] = round(first_s + again.diagnostics["timings_s"]["total"], 4)
        best.diagnostics["iterations"]["focal_passes"] = 2
        return best


def _searches_focal(problem):
    """Whether the focal length is searched over the full energy (:func:`.fit.refine_focal`).

    Only for an unknown focal length and exact annotations (no focal prior):
    the energy's profile in the focal length is so flat (curvature about 0.1
    to 0.2 per unit of log f squared, in pixels squared, at 4-5 m) that
    with noisy points the focal prior decides it, and the search would only
    cost time (docs/design/keyframes.md, "Exact recovery of an unknown focal length").
    """
    return problem.focal is None and not float(problem.annotation_sigma_px) > 0


def _solve(problem, weights, log, f_start=None):
    w = weights or Weights()
    t_start = time.perf_counter()
    timings = {}
    warnings = list(problem.warnings)
    K = problem.K
    search_focal = _searches_focal(problem)
    if search_focal:
        # exact points: the focal length is the energy's, as the poses are (the
        # pose prior is off too); its prior would pull it to the first guess
        w = dataclasses.replace(w, focal_prior=np.inf)

    def tick(name, t0):
        timings[name] = round(time.perf_counter() - t0, 4)
        return time.perf_counter()

    def progress(f, text):
        if log is not None:
            log.progress(f, text)
            log.check_cancelled()

    log_s0, s_sigma, scale_source, scale_observable = scale_setup(problem)
    if not scale_observable:
        warnings.append(f"metric scale not observable ({scale_source}); enter the actor's height_m "
                        "for metric bone lengths")
    f_prior = None if problem.known_focal else focal_guess(problem)
    f0 = float(problem.focal[0]) if problem.known_focal else (f_start or f_prior)
    f_init = problem.focal if problem.known_focal else np.full(K, f0)
    cam = CameraModel(K, problem.R, problem.t, problem.focal, problem.principal)

    # step 1: sign-free root depths and lengths
    progress(0.05, "keyframes: root depths")
    t0 = time.perf_counter()
    sf = solve_sign_free(problem, f_init, log_s0, s_sigma, w, IMAGE_NOISE_PX)
    t0 = tick("sign_free", t0)
    nrm = normalized_rays(problem, f_init)
    rays = np.concatenate([np.nan_to_num(nrm), np.ones((K, len(names.POINTS), 1))], axis=-1)

    # depth signs, root depths with signs, the world frame; then step 1 again
    # with each bone at its depth in those poses, and the signs again
    progress(0.15, "keyframes: depth signs")
    for rnd in range(2):
        L17 = sf.group_lengths[BONE_GROUP]
        soles0 = sole_centre(problem.sole_heights, np.exp(sf.log_scale), problem.sole_lift)
        choice, Xw, cam_params, ground_info = _initial_poses(
            problem, w, rays, sf.root_depth, L17, soles0, float(np.mean(f_init)), cam,
            previous=None if rnd == 0 else choice.signs)
        if rnd == 0:
            factors = pair_depth_factors(choice.points, choice.points[:, _P["pelvis"], 2])
            sf = solve_sign_free(problem, f_init, log_s0, s_sigma, w, IMAGE_NOISE_PX,
                                 depth_factor=factors, start=sf)
    if ground_info is not None:
        if ground_info.mode not in ("plane", "world_up"):
            warnings.append(ground_info.message)
        w = dataclasses.replace(w, tilt_prior_deg=ground_info.prior_deg[0],
                                roll_prior_deg=ground_info.prior_deg[1],
                                tilt_prior_centre=ground_info.prior_centre[0],
                                roll_prior_centre=ground_info.prior_centre[1])
    t0 = tick("signs", t0)

    # step 2: the constrained problem, in the skeleton model's coordinates
    progress(0.3, "keyframes: constrained refinement")
    dist0 = [np.mean(np.linalg.norm(Xw[c.keys, c.points[0]] - Xw[c.keys, c.points[1]], axis=-1))
             for c in problem.distance]
    shared0 = np.concatenate([np.log(sf.group_lengths), cam_params, soles0, [sf.log_scale], dist0])
    energy = Energy(problem, cam, w, s_sigma, log_s0, focal0=f_prior)
    q0 = initial_q(Xw)
    prior = pose_prior(problem.annotation_sigma_px, problem.pose_prior)
    # Step 2 first honours the hints' signs only, then their margin off the
    # hinge (Weights.hint_margin) for a few steps from there: from the start
    # the margin sends some captures to other basins (docs/design/keyframes.md,
    # "Session 10").
    first = (Energy(problem, cam, dataclasses.replace(w, hint_margin=0.0), s_sigma, log_s0, focal0=f_prior)
             if w.hint_margin > 0 else energy)
    # With noisy points an unknown focal length is held at its first guess
    # through step 2: the keyframes' points do not tell it (a camera of 800 px
    # started at 1408 stayed at 1159-1410 after 50 steps under the minimal
    # prior; under the learnt prior the steps move it the wrong way, the demo's
    # 4.9 -> 38 %), and the steps it took under the minimal prior were the
    # learnt prior's that the poses lacked (docs/design/keyframes.md, "Session
    # 11: an unknown focal length held at its first guess").
    hold_focal = not problem.known_focal and not search_focal
    lo, up = held_focal_bounds(energy, shared0) if hold_focal else (None, None)
    q, s3, X3, res = fit_skeleton(first, q0, shared0, max_iter=FIT_ITERATIONS, shared_lower=lo,
                                  shared_upper=up, pose_prior=prior, backtrack=FIT_BACKTRACK)
    iterations = res.iterations
    if first is not energy:
        q, s3, X3, res = fit_skeleton(energy, q, s3, max_iter=MARGIN_ITERATIONS, shared_lower=lo,
                                      shared_upper=up, pose_prior=prior, backtrack=FIT_BACKTRACK)
        iterations += res.iterations
    focal_rounds = None
    if search_focal:
        q, s3, X3, res, focal_rounds = refine_focal(
            energy, q, s3, pose_prior=prior,
            inner_iter=FOCAL_INNER_ITERATIONS, backtrack=FIT_BACKTRACK)
        iterations += res.iterations
    t0 = tick("refine", t0)

    # outputs in the spec's world
    L = energy.layout
    R3, t3, f3, *_ = cam.evaluate(s3[L.cam])
    R3, t3 = np.array(R3), np.array(t3)
    lengths = np.exp(s3[L.lengths])[BONE_GROUP]
    soles = s3[L.soles].copy()
    reproj = energy.reprojection_px(X3, s3)
    if not problem.known_pose:
        # world origin under the first keyframe's pelvis (the camera looks along +y)
        shift = np.array([X3[0, _P["pelvis"], 0], X3[0, _P["pelvis"], 1], 0.0])
        X3 = X3 - shift
        q = q.copy()
        q[:, :3] -= shift
        t3 = t3 + np.einsum("kab,b->ka", R3, shift)

    # diagnostics
    diag = {}
    rms = float(np.sqrt(np.nanmean(reproj ** 2))) if np.isfinite(reproj).any() else 0.0
    sigma2 = max(1.0, rms ** 2)
    n_q = K * N_DOFS
    combos = {}
    n_all = res.A.shape[0]
    if cam.free_focal:
        combos["focal"] = np.eye(n_all)[n_q + L.cam.start + cam.focal_slot]
    if scale_observable and problem.height_m is None:
        # log of the standing height: what the metric scale is
        v = np.zeros(n_all)
        glen = np.exp(s3[L.lengths])
        h = standing_height_groups(glen, s3[L.soles][0])
        v[n_q + L.lengths.start + np.array(HEIGHT_GROUPS)] = glen[HEIGHT_GROUPS] / h
        v[n_q + L.soles.start] = 1.0 / h
        combos["scale"] = v
    # soles the user measured are known; a shoe's lift is a guess the images do not check
    measured = np.isfinite(problem.sole_heights) & ~(problem.sole_lift > 0)
    soles_free = bool(problem.ground) and not measured.any()
    if soles_free:
        for i, key in enumerate(("heel", "ball")):
            combos[key] = np.eye(n_all)[n_q + L.soles.start + i]
    stds = _std_of(res.A, combos, sigma2)
    if soles_free:
        sole_std = [float(stds["heel"]), float(stds["ball"])]
        per_m = _depth_per_sole(problem, X3, R3, t3)
        diag["sole_std_m"] = sole_std
        diag["sole_depth_per_m"] = per_m
        lifted = bool(np.any(problem.sole_lift > 0))
        warning = _sole_warning(sole_std, per_m, soles, w.sole_given if lifted else w.sole, w.sole, lifted)
        if warning:
            warnings.append(warning)
    if "focal" in stds:
        rel = float(np.expm1(stds["focal"]))
        diag["focal_rel_std"] = rel
        if rel > FOCAL_WARN_REL or hold_focal:
            warnings.append(_focal_warning(problem, X3, R3, t3, rel, float(f3[0]) if hold_focal else None))
    if "scale" in stds:
        rel = float(np.expm1(stds["scale"]))
        diag["scale_rel_std"] = rel
        if rel > SCALE_WARN_REL:
            warnings.append(f"metric scale poorly determined (about ±{100 * rel:.0f} %) by the {scale_source}; "
                            "enter the actor's height_m")
    warnings += _hint_violations(problem, X3, R3, w.parallel_m, reproj, margin=w.hint_margin)
    warnings += _annotation_misses(problem, reproj)
    ambiguous = {int(problem.frames[k]): bones for k, bones in sorted(choice.ambiguous.items())}
    status, message = "converged", ""
    if not np.all(np.isfinite(X3)):
        status, message = "failed", "the solve diverged (non-finite poses)"
    timings["total"] = round(time.perf_counter() - t_start, 4)
    diag.update({
        "status": status,
        "message": message,
        "timings_s": timings,
        "reprojection_px_mean": float(np.nanmean(reproj)),
        "reprojection_px_per_frame": [float(np.nanmean(r)) for r in reproj],
        "reprojection_px_max": float(np.nanmax(reproj)),
        "scale_source": scale_source,
        **({} if problem.known_focal else {"focal_source": focal_source(problem)}),
        "ambiguous_bones": {str(f): b for f, b in ambiguous.items()},
        "iterations": {"sign_free": sf.iterations, "refine": iterations,
                       **({} if focal_rounds is None else {"focal_rounds": focal_rounds})},
        "refine_status": res.status,
        "warnings": warnings,
    })
    if search_focal:
        diag["_cost"] = float(res.cost)     # for solve_problem's choice of pass; removed there
    if ground_info is not None:
        diag["ground"] = {"mode": ground_info.mode, "contact_places": ground_info.places,
                          "message": ground_info.message}
    return KeyframeSolution(problem.frames.copy(), q, X3, lengths, soles, np.asarray(f3, float).copy(),
                            R3, t3, reproj, diag)


def _depth_per_sole(problem, X, R, t):
    """How far (m) along its viewing ray a ground contact moves per metre of sole
    height: ``1 / |sin|`` of the ray's angle to the floor, the median over the
    ground contacts at their keyframes.  The images fix a contact's ray and the
    contact fixes its height, so the sole decides where on the ray it is: seen at
    a grazing angle (a camera low and far), by several times its error."""
    out = []
    for c in problem.ground:
        for k in c.keys:
            C = -R[k].T @ t[k]
            d = X[k, c.point] - C
            sz = abs(d[2]) / max(np.linalg.norm(d), 1e-9)
            out.append(1.0 / max(sz, 1e-3))
    return float(np.median(out)) if out else float("nan")


def _sole_warning(sole_std, per_m, soles, prior_sigma, guess_sigma, lifted=False):
    """The warning when the soles decide the key poses' depth, or None.

    The images measure the heel (the lever: a foot stands on it) when its
    posterior is narrower than its prior, ``prior_sigma`` (``SOLE_MEASURED_SHARE``).
    Where they do not, the depth rests on an estimate: the bare foot's, which
    footwear puts off, or (``lifted``) a typical shoe's.  The warning says how far
    a centimetre of sole moves the actor when ``guess_sigma``, how far such an
    estimate can be off, moves it more than ``SOLE_WARN_DEPTH_M``; for a shoe it
    asks for the measured heights.
    """
    if not np.isfinite(per_m) or sole_std[0] < SOLE_MEASURED_SHARE * prior_sigma:
        return None
    if per_m * guess_sigma <= SOLE_WARN_DEPTH_M:
        return None
    angle = np.degrees(np.arcsin(1.0 / per_m))
    head = (f"sole heights not measured: the camera sees the feet {angle:.0f} degrees from the floor's "
            f"plane, so 1 cm of sole height moves the actor {per_m:.0f} cm along the viewing rays, and "
            f"the key poses' depth rests on the ")
    soles_cm = f"(heel {100 * soles[0]:.1f} cm, ball {100 * soles[1]:.1f} cm)"
    if lifted:
        return (head + f"estimate for the footwear's lift {soles_cm}; measure the actor's shoes and "
                "enter the heel and ball heights (actor sole_heights_m; in Blender, the actor's Heel "
                "and Ball Height)")
    return (head + f"bare-foot estimate {soles_cm}; if the actor wears shoes, enter the heel and ball "
            "heights (actor sole_heights_m; in Blender, the actor's Heel and Ball Height, or its Shoes "
            "button)")


def _focal_warning(problem, X, R, t, rel, held_px=None):
    """The warning on an unknown focal length: how well the annotations determine
    it (``rel``, relative standard deviation) and why.  ``held_px``: the first
    guess it was held at (pixels) for noisy points, None when it was solved for."""
    Xc = np.einsum("kab,kjb->kja", R, X) + t[:, None, :]
    z = Xc[..., 2][problem.observed]
    depth_ratio = float(np.std(z) / max(np.mean(z), 1e-9))
    kind = ("unobservable" if rel > FOCAL_BAD_REL else "poorly determined" if rel > FOCAL_WARN_REL
            else "determined")
    if depth_ratio < 0.05:
        why = (f"the actor's depth varies by only {100 * depth_ratio:.1f} % of the camera distance, so the "
               "view is nearly orthographic and distance and focal length trade off")
    elif not problem.ground and problem.height_m is None:
        why = "there are no ground contacts and no height to relate image size to distance"
    else:
        why = "the poses and contacts constrain the perspective too weakly"
    fix = "enter camera.focal_px if it is known"
    if held_px is None:
        return f"focal length {kind} (about ±{100 * rel:.0f} %): {why}; {fix}"
    how = (f"the annotations would determine it to about ±{100 * rel:.0f} %, but with noisy points the "
           "solve does not search it" if kind == "determined" else
           f"the annotations leave it {kind} (about ±{100 * rel:.0f} %): {why}")
    lens = problem.lens
    if lens.equivalent_mm is not None:
        return (f"focal length not measured: held at the video's stated lens, {held_px:.0f} px (a "
                f"{lens.equivalent_mm:g} mm equivalent, from its {lens.source}); {how}; if the clip was "
                "cropped or stabilised after recording, enter camera.focal_px (or measure it with Focal Length "
                "from Lines in the add-on)")
    mm = equivalent_from_focal_px(held_px, *problem.image_size)
    return (f"focal length not measured: held at its first guess, {held_px:.0f} px (a {mm:.0f} mm lens in "
            f"full-frame terms); {how}; {fix} (the lens's focal length, or Static, Known Focal in the add-on, "
            "or measure it there with Focal Length from Lines)")


def _annotation_misses(problem, reproj):
    """A warning naming the keyframes whose solved pose misses its annotated points
    by far more than they were placed to (rms over the points, pixels).

    Such a pose is not a measurement of the actor: a point clicked on the wrong
    joint, a wrong hint or contact, or a pose the contacts do not support (an
    actor seated on something the capture does not mark) pulls it off the
    images.  Measured at 2 px (docs/design/keyframes.md, "Session 10"): on the
    keyframe benchmark no keyframe's rms exceeds 2.7 px; on the held-out clips
    that are 10-226 cm off, keyframes miss by 6-37 px.
    """
    rms = np.sqrt(np.nanmean(reproj ** 2, axis=1))     # unannotated points are NaN
    limit = max(MISS_MIN_PX, MISS_FACTOR * float(problem.annotation_sigma_px))
    bad = np.flatnonzero(rms > limit)
    if not len(bad):
        return []
    worst = bad[np.argsort(-rms[bad])][:5]
    where = ", ".join(f"{int(problem.frames[k])} ({rms[k]:.0f} px)" for k in sorted(worst))
    more = f" and {len(bad) - len(worst)} more" if len(bad) > len(worst) else ""
    return [f"keyframes {where}{more}: the solved pose misses the annotated points by far more than "
            f"the {problem.annotation_sigma_px:g} px they were placed to (rms); check those keyframes for a "
            "point on the wrong joint, a wrong bone direction or contact, or a support the actor rests "
            "on that no contact marks"]


def _hint_violations(problem, X, R, parallel_m, reproj, tol=0.02, at_bound=0.003, margin=0.0):
    """Warnings for direction hints that contradict the annotation or the other hints.

    A hint the solution breaks by more than ``tol`` (m) is reported; so is one
    the solution keeps only at its bound (``margin`` of depth change on the
    hinted side) while the bone's ends land far from their annotations (more
    than 2 px and 4 times the median image error): the stiff hint then holds
    by pulling the pose off the images.
    """
    out = []
    med = float(np.nanmedian(reproj)) if np.isfinite(reproj).any() else 0.0
    far_px = max(2.0, 4.0 * med)
    inv = {HINT_CHILD_FARTHER: "parent_closer", HINT_CHILD_NEARER: "child_closer", HINT_PARALLEL: "parallel"}
    for k, b in zip(*np.nonzero(problem.hints != HINT_NONE)):
        bone = names.BONES[b]
        pa, ch = (_P[n] for n in names.BONE_ENDS[bone])
        dz = float(R[k, 2] @ (X[k, ch] - X[k, pa]))
        code = int(problem.hints[k, b])
        slack = {HINT_CHILD_FARTHER: dz, HINT_CHILD_NEARER: -dz}.get(code, parallel_m - abs(dz))
        off = np.nanmax([reproj[k, pa], reproj[k, ch], 0.0])
        if slack < -tol:
            why = (f"the other constraints put its child {abs(dz) * 100:.0f} cm "
                   f"{'nearer' if dz < 0 else 'farther'} than its parent")
        elif slack - (margin if code != HINT_PARALLEL else 0.0) < at_bound and off > far_px:
            why = f"keeping it pulls the bone's ends {off:.1f} px off their annotations"
        else:
            continue
        out.append(f"keyframe {problem.frames[k]}: {bone} is hinted \"{inv[code]}\" but {why}; the hint "
                   "contradicts the annotation or other hints: check it")
    return out
