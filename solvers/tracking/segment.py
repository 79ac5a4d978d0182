"""Track the points of one segment: from one keyframe to the next, all frames at once.

Problem statement in :mod:`.objective`; this module sets it up (region sizes,
sampling strides, keyframe templates, user constraints, the start), solves it
with a bounded Levenberg-Marquardt method (:mod:`.solve`: analytic sparse
Jacobian, banded Cholesky steps; ``scipy.optimize.least_squares`` with
``solver="trf"``), and runs the occlusion pass: regions whose
histogram ends far from its template are hidden at that frame, so their weight
is lowered, the hidden points restart from a bridge across the gap and the
segment is solved again, which lets the smoothness and length terms carry
them instead of the occluder dragging them away.
"""

import contextlib
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from ..blas_threads import single_blas_thread

from .features import DEFAULT_BINS, HistogramBins, disc_histograms, ellipse_histograms
from .model import DISC_RADIUS_M, image_scale, region_sizes
from .objective import SegmentProblem
from .sequential import sequential_guess
from .solve import levenberg_marquardt
from .flow import flow_guess, local_motion

__all__ = ["TrackOptions", "SegmentResult", "track_segment", "one_thread"]


@contextlib.contextmanager
def one_thread():
    """Context in which OpenBLAS and OpenCV use one thread each.

    The work is many small batched products, factorisations and pyramids:
    thread pools only add synchronisation, and on a machine whose cores are
    busy with other jobs they only compete for them (measured: a 20-frame
    segment 0.50 s wall with the pools, 0.37 s without, on an idle 2-core
    machine).
    """
    n_cv = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with single_blas_thread():
            yield
    finally:
        cv2.setNumThreads(n_cv)


@dataclass(frozen=True)
class TrackOptions:
    """Tracker settings (the paper's values where it gives them).

    Attributes
    ----------
    sigma : float
        Lorentzian scale of the Bhattacharyya distance (paper: 0.25).
    lambda_e : float
        Weight of the state smoothness term, per px^2 of second difference
        (paper: 0.0015).
    lambda_beta : float
        Weight of the template-weight smoothness term (paper: 0.5).
    bins : HistogramBins
    alpha : float
        Ellipse semi-axis along a bone as a fraction of the endpoint distance
        (0.5: the ellipse ends at the joints).
    width_scale : float
        Ellipse semi-axis across a bone as a fraction of the segment's
        anthropometric half-width.
    disc_scale : float
        Radius of the discs around points as a fraction of
        ``model.DISC_RADIUS_M``.
    samples : int
        Target number of sampled pixels per region (sets its stride).
    max_nfev : int
        Evaluation budget of one least-squares solve.
    lsmr_iterations : int
        With ``solver="trf"``: iteration cap of the inexact trust-region
        step (``lsmr``): a rough step is enough far from the optimum and
        costs a fraction.
    occlusion_distance : float
        A region whose distance to its template exceeds this, and
        ``occlusion_ratio`` times its lower quartile over the segment, is taken as
        hidden at that frame.
    occlusion_ratio : float
    occluded_weight : float
        Weight of a hidden region's image term in the second pass.
    lambda_length : float
        Weight (per px^2) of the pull of every bone's image length towards
        the linear interpolation of its keyframe lengths: on a limb of one
        uniform cloth the histograms cannot tell where along it the middle
        joint is, the length can (0 disables it).
    init : {"sequential", "flow", "linear"}
        Start of the batch solve when no guess is given: frame-by-frame
        kernel tracking from both keyframes (:mod:`.sequential`), Lucas-Kanade
        flow from both keyframes (:func:`.flow.flow_guess`), or the paper's
        linear interpolation of the keyframes.
    sequential_sampling : float
        Fraction of ``samples`` the sequential start samples per region.
    sequential_every : int
        The sequential start solves every this many frames (the flow
        prediction spans the gap) and interpolates the rest.
    sequential_iterations : int
        Levenberg-Marquardt steps per frame of the sequential start.
    first_pass_nfev : int
        Evaluation budget of the first solve when a second one follows.
    joint_discs : bool
        Follow every tracked point with a disc as well (:func:`.model.build_model`);
        off, only points that end no tracked bone get one (the paper's
        bones-only model).  Used by the pipeline when it builds the model.
    motion_weight : float
        Weight (per px^2) of the local-flow term (0: off; needs the gray
        frames).
    motion_tolerance : float
        Forward-backward flow error (px) at which a flow measurement's weight
        halves.
    first_pass_flow : bool
        Measure the local flow for the first solve too (at the start);
        off, the first solve has no flow term and the flow is measured once,
        at its solution.
    solver : {"lm", "trf"}
        ``"lm"``: Levenberg-Marquardt with a banded Cholesky step
        (:mod:`.solve`); ``"trf"``: ``scipy.optimize.least_squares``'
        trust-region reflective method with ``lsmr`` (the first version).
    """

    sigma: float = 0.25
    lambda_e: float = 0.0015
    lambda_beta: float = 0.5
    bins: HistogramBins = DEFAULT_BINS
    alpha: float = 0.5
    width_scale: float = 1.0
    disc_scale: float = 1.3
    samples: int = 100
    max_nfev: int = 20
    lsmr_iterations: int = 40
    occlusion_distance: float = 0.3
    occlusion_ratio: float = 1.7
    occluded_weight: float = 0.02
    init: str = "sequential"
    lambda_length: float = 0.01
    sequential_sampling: float = 0.4
    sequential_every: int = 1
    sequential_iterations: int = 3
    joint_discs: bool = True
    first_pass_nfev: int = 4
    motion_weight: float = 0.05
    motion_tolerance: float = 0.5
    solver: str = "lm"
    first_pass_flow: bool = False


@dataclass
class SegmentResult:
    """Tracked positions of one segment.

    Attributes
    ----------
    uv : ndarray (T+1, P, 2)
        Point positions at every frame of the segment, keyframes included (px).
    distance : ndarray (T+1, R)
        Bhattacharyya distance of every region to its template (0 at keys).
    hidden : ndarray (T+1, R) bool
        Regions the occlusion pass took as hidden.
    beta : ndarray (T+1, R)
        Template weights (0 at the first keyframe, 1 at the second).
    status : int
        ``scipy.optimize.least_squares`` status of the last solve (0: the
        evaluation budget ran out; there was nothing to solve when -2).
    message : str
    nfev : int
        Function evaluations, all solves.
    cost : float
        Final value of the objective.
    flow : ndarray (T, P, 2) or None
        Local flow of every point from each frame to the next, measured where
        the last solve started (None without gray frames).
    flow_error : ndarray (T, P) or None
        Its forward-backward error (px).
    passes : tuple of two ndarray (T-1, P, 2) or None
        The forward and backward frame-by-frame tracks of the sequential
        start (in-between frames), when it was used.
    point_radius : ndarray (T+1, P) or None
        Radius of the disc around each point (px; for a point without a
        disc, the radius one would have): the image scale the confidence
        measures distances in.
    """

    uv: np.ndarray
    distance: np.ndarray
    hidden: np.ndarray
    beta: np.ndarray
    status: int
    message: str
    nfev: int
    cost: float
    flow: object = None
    flow_error: object = None
    passes: object = None
    point_radius: object = None


def _templates(Q, model, uv, k, half_height, radius, stride, alpha, M):
    """Histograms ``(R, M)`` of every region at row ``k`` of ``Q``."""
    G = len(model.bones)
    out = []
    if G:
        a = uv[model.bone_ends[:, 0]]
        b = uv[model.bone_ends[:, 1]]
        p, _ = ellipse_histograms(Q, np.full(G, k), a, b, half_height, M, alpha,
                                  stride[:G], jacobian=False)
        out.append(p)
    if len(model.discs):
        p, _ = disc_histograms(Q, np.full(len(model.discs), k), uv[model.discs], radius, M,
                               stride[G:], jacobian=False)
        out.append(p)
    return np.concatenate(out, axis=0)


def _strides(model, uv0, uv1, half_height, radius, alpha, samples):
    """Pixel step per region so that about ``samples`` pixels fall inside it."""
    G = len(model.bones)
    areas = []
    if G:
        L = np.maximum(
            np.linalg.norm(uv0[model.bone_ends[:, 1]] - uv0[model.bone_ends[:, 0]], axis=1),
            np.linalg.norm(uv1[model.bone_ends[:, 1]] - uv1[model.bone_ends[:, 0]], axis=1))
        areas.append(np.pi * alpha * L * half_height.max(axis=0))
    if len(model.discs):
        areas.append(np.pi * radius.max(axis=0) ** 2)
    area = np.concatenate(areas)
    return np.maximum(1, np.floor(np.sqrt(area / samples))).astype(np.int64)


def _hidden(distance, options):
    """Regions far from their template at a frame, relative to the segment's norm."""
    d = distance[1:-1]
    # a low percentile: long occlusions must not raise the region's norm
    typical = np.percentile(d, 25, axis=0, keepdims=True)
    hidden = np.zeros(distance.shape, bool)
    hidden[1:-1] = (d > options.occlusion_distance) & (d > options.occlusion_ratio * typical)
    # close gaps of one or two frames: a region that looks right between two
    # hidden frames has most likely been dragged onto a look-alike
    for gap in (1, 2):
        bridge = hidden[:-gap - 1] & hidden[gap + 1:]    # hidden at t and t + gap + 1
        for k in range(1, gap + 1):
            hidden[k:k + len(bridge)] |= bridge
    hidden[0] = hidden[-1] = False
    return hidden


def point_hidden(model, hidden):
    """Points whose own evidence is hidden ``(T+1, P)``.

    A point with a disc is hidden with its disc; a point without one when all
    its bones are.
    """
    T1 = hidden.shape[0]
    G = len(model.bones)
    out = np.zeros((T1, model.n_points), bool)
    has_disc = np.zeros(model.n_points, bool)
    has_disc[model.discs] = True
    out[:, model.discs] = hidden[:, G:]
    for p in np.flatnonzero(~has_disc):
        bones = np.flatnonzero((model.bone_ends == p).any(axis=1))
        out[:, p] = hidden[:, bones].all(axis=1)
    return out


def _spread_hidden(model, hidden):
    """Hide the bones that end at a hidden point as well: part of them is covered."""
    out = hidden.copy()
    G = len(model.bones)
    if G:
        ph = point_hidden(model, hidden)
        out[:, :G] |= ph[:, model.bone_ends[:, 0]] | ph[:, model.bone_ends[:, 1]]
    return out


def _bridge(X, lost, free):
    """Replace the lost free positions by interpolation between the kept ones."""
    X = X.copy()
    t = np.arange(X.shape[0], dtype=float)
    for p in range(X.shape[1]):
        gone = lost[:, p] & free[:, p]
        if not gone.any():
            continue
        kept = np.flatnonzero(~gone)
        for k in range(2):
            X[gone, p, k] = np.interp(t[gone], kept, X[kept, p, k])
    return X


def track_segment(Q, model, uv0, uv1, constraints=None, options=TrackOptions(),
                  sizes=None, guess=None, gray=None):
    """Track the model's points from one keyframe to the next.

    Parameters
    ----------
    Q : ndarray (T+1, H, W) uint8
        Bin images (:func:`features.quantize`) of the segment's frames, the two
        keyframes first and last; ``T >= 2``.
    model : TrackModel
    uv0, uv1 : ndarray (P, 2)
        Tracked points at the two keyframes (px).
    constraints : dict, optional
        ``{(t, point_index): (u, v)}``: positions the user placed at in-between
        frames ``0 < t < T``; they are kept exactly.
    options : TrackOptions
    sizes : tuple, optional
        ``((half_height0, half_height1), (radius0, radius1))`` region sizes at
        the two keys (px); by default from :func:`model.region_sizes`.
    guess : ndarray (T+1, P, 2), optional
        Starting positions (e.g. :func:`flow.flow_guess`); linear
        interpolation of the keyframes by default.  It is bent to meet the
        constraints.
    gray : sequence of ndarray (H, W) uint8, optional
        The frames in gray levels, for the local-flow term.

    Returns
    -------
    SegmentResult
    """
    with one_thread():
        return _track_segment(Q, model, uv0, uv1, constraints, options, sizes, guess, gray)


def _track_segment(Q, model, uv0, uv1, constraints, options, sizes, guess, gray):
    Q = np.asarray(Q)
    T = Q.shape[0] - 1
    H = Q.shape[1]
    P = model.n_points
    uv0 = np.asarray(uv0, float).reshape(P, 2)
    uv1 = np.asarray(uv1, float).reshape(P, 2)
    if T < 2:
        raise ValueError(f"keyframes {T} frame(s) apart: a segment needs at least one frame "
                         "between its keyframes")
    if options.init not in ("sequential", "flow", "linear"):
        raise ValueError(f"init: expected 'sequential', 'flow' or 'linear', got {options.init!r}")
    if options.solver not in ("lm", "trf"):
        raise ValueError(f"solver: expected 'lm' or 'trf', got {options.solver!r}")
    if options.init == "flow" and gray is None:
        raise ValueError("init 'flow' needs the gray frames (gray=...)")
    if sizes is None:
        hh0, rad0 = region_sizes(model, uv0, H, options.width_scale, options.disc_scale)
        hh1, rad1 = region_sizes(model, uv1, H, options.width_scale, options.disc_scale)
    else:
        (hh0, hh1), (rad0, rad1) = sizes
    w = np.linspace(0.0, 1.0, T + 1)[:, None]
    half_height = (1 - w) * np.asarray(hh0, float)[None] + w * np.asarray(hh1, float)[None]
    radius = (1 - w) * np.asarray(rad0, float)[None] + w * np.asarray(rad1, float)[None]

    if len(model.discs):
        point_radius = np.repeat(radius.mean(axis=1, keepdims=True), P, axis=1)
    else:
        r0 = DISC_RADIUS_M * options.disc_scale * image_scale(model, uv0, H)
        r1 = DISC_RADIUS_M * options.disc_scale * image_scale(model, uv1, H)
        point_radius = np.repeat((1 - w) * r0 + w * r1, P, axis=1)

    state = np.zeros((T + 1, P, 2))
    state[0] = uv0
    state[-1] = uv1
    free = np.ones((T + 1, P), bool)
    free[0] = free[-1] = False
    for (t, p), xy in (constraints or {}).items():
        if not 0 < t < T:
            raise ValueError(f"constraint at segment frame {t} is not between the keyframes")
        state[t, p] = xy
        free[t, p] = False

    G = len(model.bones)
    L0 = np.linalg.norm(uv0[model.bone_ends[:, 1]] - uv0[model.bone_ends[:, 0]], axis=1)
    L1 = np.linalg.norm(uv1[model.bone_ends[:, 1]] - uv1[model.bone_ends[:, 0]], axis=1)
    bone_length = (1 - w) * L0[None] + w * L1[None]
    M = options.bins.count
    stride = _strides(model, uv0, uv1, half_height, radius, options.alpha, options.samples)
    templates = np.stack([
        _templates(Q, model, uv0, 0, half_height[0], radius[0], stride, options.alpha, M),
        _templates(Q, model, uv1, T, half_height[-1], radius[-1], stride, options.alpha, M)])

    use_motion = gray is not None and options.motion_weight > 0

    measured = {}

    def problem(weight, X, lost=None):
        motion = motion_weight = None
        if X is not None and use_motion:
            motion, err = local_motion(gray, X)
            measured["flow"] = (motion, err)
            motion_weight = options.motion_weight / (1.0 + (err / options.motion_tolerance) ** 2)
            if lost is not None:
                # the flow of a hidden point follows the occluder
                motion_weight[lost[:-1] | lost[1:]] = 0.0
        return SegmentProblem(Q, M, model.bone_ends, model.discs, state, free, templates,
                              half_height, radius, stride, options.alpha, options.sigma,
                              options.lambda_e, options.lambda_beta, region_weight=weight,
                              motion=motion, motion_weight=motion_weight,
                              bone_length=bone_length, lambda_length=options.lambda_length)

    def solve(prob, z, budget):
        if options.solver == "lm":
            return levenberg_marquardt(prob.fun, prob.jac, z, prob.bounds(), max_nfev=budget,
                                       xtol=1e-4, ftol=1e-4)
        return least_squares(prob.fun, z, jac=prob.jac, bounds=prob.bounds(), method="trf",
                             tr_solver="lsmr", tr_options={"maxiter": options.lsmr_iterations},
                             x_scale="jac", max_nfev=budget, xtol=1e-4, ftol=1e-4)

    passes = None
    if guess is None and options.init == "sequential":
        mid = T // 2
        # coarser sampling: a start only needs to be inside the batch's basin
        coarse = _strides(model, uv0, uv1, half_height, radius, options.alpha,
                          options.samples * options.sequential_sampling)
        coarse_templates = np.stack([
            _templates(Q, model, uv0, 0, half_height[0], radius[0], coarse, options.alpha, M),
            _templates(Q, model, uv1, T, half_height[-1], radius[-1], coarse, options.alpha, M)])
        guess, fwd, bwd = sequential_guess(Q, model, uv0, uv1, coarse_templates, half_height[mid],
                                           radius[mid], coarse, options.alpha, options.sigma,
                                           iters=options.sequential_iterations, gray=gray,
                                           every=options.sequential_every)
        passes = (fwd, bwd)
    elif guess is None and options.init == "flow" and gray is not None:
        guess, fwd, bwd = flow_guess(gray, uv0, uv1)
        passes = (fwd[1:-1], bwd[1:-1])
    prob = problem(None, None)
    z = prob.initial_guess(guess)
    hidden = np.zeros((T + 1, model.n_regions), bool)
    if prob.n == 0:
        return SegmentResult(state, prob.distances(z), hidden, prob.unpack(z)[1], -2,
                             "every position is fixed", 0, 0.0, point_radius=point_radius)
    nfev = 0
    # a short solve from the start, the occlusion judgement, then the solve
    # that counts (hidden regions down-weighted, flow measured again)
    for attempt in range(2):
        X, beta = prob.unpack(z)
        lost = point_hidden(model, hidden)
        # hidden points restart from a bridge over the gap: where the occluder
        # dragged them is no start at all; the flow is measured where the
        # points now are
        X = _bridge(X, lost, free)
        weight = np.where(hidden, options.occluded_weight, 1.0)
        measure = use_motion and (attempt == 1 or options.first_pass_flow)
        prob = problem(weight, X if measure else None, lost)
        z = np.concatenate([X[free].reshape(-1), beta[1:-1].reshape(-1)])
        sol = solve(prob, z, options.first_pass_nfev if attempt == 0 else options.max_nfev)
        nfev += sol.nfev
        z = sol.x
        distance = prob.distances(z)
        found = _spread_hidden(model, _hidden(distance, options))
        if attempt == 0 and not (found.any() or use_motion):
            break
        hidden |= found
    X, beta = prob.unpack(sol.x)
    # the last pass started from the measured positions and moved them little:
    # its flow measurement serves the confidence as well
    if "flow" in measured:
        flow, flow_error = measured["flow"]
    elif gray is not None:
        flow, flow_error = local_motion(gray, X)
    else:
        flow = flow_error = None
    return SegmentResult(uv=X, distance=distance, hidden=hidden, beta=beta,
                         status=int(sol.status), message=str(sol.message), nfev=nfev,
                         cost=float(sol.cost), flow=flow, flow_error=flow_error,
                         passes=passes, point_radius=point_radius)
