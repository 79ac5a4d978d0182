"""Solve the segments of an actor, in parallel, with progress and cancellation.

Segments between consecutive keyframes are independent programs: each fixes
its end controls to the key poses, so the motion is continuous at the
keyframes by construction; velocities may differ across a keyframe, and the
jump is reported (``velocity_jump_at_keyframes``).  Segments run in a process
pool (``fork`` where the platform has it: the children inherit the casadi
Functions already built, so they start at once; elsewhere ``spawn``), longest
first.  The parent polls ``log.cancelled()``; a cancellation sets an event
every running IPOPT checks at each iteration (its iteration callback), so the
pool stops within an iteration.
"""

import multiprocessing as mp
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from dataclasses import replace

import numpy as np

from ..log import Cancelled
from ..skeleton.definition import N_DOFS
from . import framemodel
from .oracle import point_hessian_function
from .relax import solve_relaxed
from .resolve import WARM_IPOPT
from .transcription import solve_segment

__all__ = ["solve_segments", "velocity_pass", "default_workers"]

_CANCEL = None


def default_workers(n_segments, settings):
    """Processes to use: ``settings.workers``; else one per segment when there are at
    most two per core, otherwise one per core.

    A few more processes than cores balance the queues: three segments on two
    cores end after about 1.5 segment-times when the three share the cores,
    against 2 when two processes take them in turn (the total work is the same).
    With many segments per core the longest-first queue is balanced anyway, and
    one process per core keeps the memory bounded.
    """
    if settings.workers is not None:
        return max(1, min(int(settings.workers), n_segments))
    cores = os.cpu_count() or 1
    if cores > 1 and n_segments <= 2 * cores:
        return max(1, n_segments)
    return max(1, min(cores, n_segments))


def _init_worker(event, threads):
    global _CANCEL
    _CANCEL = event
    framemodel.set_map_threads(threads)


def _cancelled():
    return _CANCEL is not None and _CANCEL.is_set()


def _work(prob, index, physics, q_init, x_init=None, ends=(None, None), ipopt_options=None,
          accel_weight=None, cancel=None):
    """One job of ``_run``: segment ``index`` (in a worker, ``cancel`` is the pool's event).

    From a cold start the swing is pulled firmly first, then lightly (``relax.py``); from a
    previous solution (``x_init``) the light pull applies at once, with ``accel_weight``
    (the weight that solution was solved with; None: the settings') recorded in the
    solution's ``stats``.
    """
    cancel = cancel or _cancelled
    if x_init is None:
        return solve_relaxed(prob, prob.segment(index), q_init=q_init, cancel=cancel, physics=physics,
                             end_velocities=ends, ipopt_options=ipopt_options)
    if accel_weight is not None:
        prob = replace(prob, settings=replace(prob.settings, accel_weight=float(accel_weight)))
    sol = solve_segment(prob, prob.segment(index), q_init=q_init, cancel=cancel,
                        physics=physics, x_init=x_init, end_velocities=ends, ipopt_options=ipopt_options)
    if accel_weight is not None:
        sol.stats["accel_weight"] = float(accel_weight)
    return sol


def _warm_functions(prob):
    """Build the frame Functions the segments need before the pool forks.

    The points' second derivatives (``oracle.point_hessian_function``: the image
    term's residual curvature, and the contact curvature when asked for) are built
    here too, once, instead of in every worker.
    """
    for points in segment_fixed_points(prob):
        framemodel.frame_functions(points)
    point_hessian_function()


def segment_fixed_points(prob):
    """The sets of fixed-contact points of ``prob``'s segments (as ``Layout.fixed_points``)."""
    return sorted({tuple(sorted({ph.point for ph in prob.segment(i).fixed})) for i in range(prob.n_segments)})


def solve_segments(prob, log, physics=True, q_init=None, workers=None, stall_iterations=None):
    """Solve every segment of ``prob``.

    The segments are solved independently (in parallel); with
    ``settings.key_poses == "soft"`` there is one program over the clip, and
    when it fails the segments are solved with the key poses held
    (``_hard_if_soft_failed``).  ``settings.continuity`` is not read here: the
    paths after this one (the loosening, refit) re-solve segments with free ends,
    so the pipeline makes the velocity continuous once, after all of them
    (:func:`velocity_pass`, ``pipeline._velocity_continuity``).

    Parameters
    ----------
    prob : ActorProblem
    log : Log
        Progress per finished segment; polled for cancellation.
    physics : bool
        False: image + smoothness only (the comparison without physics).
    q_init : ndarray (F, 37), optional
        Starting motion over all frames (default: linear interpolation).
    workers : int, optional
        Overrides ``prob.settings.workers``.
    stall_iterations : int, optional
        Stops a segment's firm solve that has come no nearer its constraints
        for this many iterations (``transcription.STALL_ITERATIONS``), as not
        converged: for a caller that solves such segments again from another
        start (the "auto" start, ``init.solve_with_start``).

    Returns
    -------
    list of SegmentSolution
        In segment order.

    Raises
    ------
    Cancelled
        The user cancelled.
    ValueError
        ``q_init`` is not a finite (F, 37) array.
    """
    n = prob.n_segments
    if q_init is not None:
        q_init = np.asarray(q_init, float)
        if q_init.shape != (prob.n_frames, N_DOFS) or not np.all(np.isfinite(q_init)):
            raise ValueError(f"q_init: expected finite poses of shape ({prob.n_frames}, {N_DOFS}) "
                             f"(frames {prob.frames[0]}..{prob.frames[-1]}), got shape {q_init.shape}")
    if workers is None:
        workers = default_workers(n, prob.settings)
    workers = max(1, min(int(workers), n))

    def init_for(i):
        if q_init is None:
            return None
        a, b = prob.segment_frames(i)
        return q_init[prob.index(a):prob.index(b) + 1]

    log.check_cancelled()
    _warm_functions(prob)
    opts = None if stall_iterations is None else {"stall_iterations": int(stall_iterations)}
    jobs = [(i, (physics, init_for(i), None, (None, None), opts)) for i in range(n)]
    first = _run(prob, jobs, workers, log, "")
    if prob.settings.key_poses == "soft":
        return _hard_if_soft_failed(prob, first, physics, q_init, workers, log)
    return _split_failed_flights(prob, first, physics, log)


def velocity_pass(prob, solutions, physics, log, workers=None, dofs=None):
    """The segments solved again with the velocity continuous at every interior keyframe.

    Each segment is re-solved from its solution (a warm start, ``resolve.WARM_IPOPT``,
    at the acceleration weight it was solved with) with the velocity at every interior
    keyframe held at the mean of the two neighbours' (so the motion is C1 across the
    keyframes: a flight split by a keyframe stays one parabola).

    Parameters
    ----------
    prob : ActorProblem
    solutions : list of SegmentSolution
        One per segment, in order.
    physics : bool
    log : Log
    workers : int, optional
    dofs : sequence of int, optional
        Only these dofs' velocities are held (``DOF_NAMES`` indices; default all).

    Returns
    -------
    list of SegmentSolution
        Where a segment's pass does not converge, its previous solution (its ends'
        velocities then differ again).
    """
    n = prob.n_segments
    if n < 2 or len(solutions) != n:
        return list(solutions)
    if workers is None:
        workers = default_workers(n, prob.settings)
    v_keys = [0.5 * (a.qd[-1] + b.qd[0]) for a, b in zip(solutions[:-1], solutions[1:])]
    if dofs is not None:
        free = np.ones(N_DOFS, bool)
        free[list(dofs)] = False
        v_keys = [np.where(free, np.nan, v) for v in v_keys]      # NaN: free (fix_end_velocity)
    jobs = []
    for i in range(n):
        ends = (v_keys[i - 1] if i > 0 else None, v_keys[i] if i < n - 1 else None)
        weight = solutions[i].stats.get("accel_weight")      # a relaxed pass's lighter one, if any
        jobs.append((i, (physics, None, solutions[i].x, ends, dict(WARM_IPOPT), weight)))
    final = _run(prob, jobs, max(1, min(int(workers), n)), log, " (continuity)")
    # a warm start that fails is tried once more from the same motion with IPOPT's own start
    # and twice the iterations (measured: the procedural jump of test_refit.py, its take-off
    # segment, under bpy 4.2's numpy and scipy: with a flier's force weight it stops at 150
    # iterations from both starts, 2 % of the body weight short at the root; given 300 the
    # second converges in 185)
    retry = {"max_iter": 2 * int(prob.settings.max_iter)}
    again = [(i, (physics, None, x, ends, dict(retry), weight)) for i, (_, _, x, ends, _, weight) in jobs
             if final[i].status not in ("converged", "cancelled")]
    if again:
        retried = _run(prob, again, max(1, min(int(workers), len(again))), log, " (continuity, again)")
        for i, _ in again:
            final[i] = retried[i]
    out = []
    for a, b in zip(solutions, final):
        if b.status not in ("converged", "cancelled"):
            out.append(a)
            continue
        for key in ("refit", "loosened", "relaxed", "start"):   # what made the solution it came from
            if key in a.stats and key not in b.stats:
                b.stats[key] = a.stats[key]
        out.append(b)
    return out


def _hard_if_soft_failed(prob, solutions, physics, q_init, workers, log):
    """The soft-key program did not converge: solve the segments with the key poses held.

    The returned motion is then the hard one, a success only if every one of
    its segments converged (else the soft program's failure is returned).
    """
    sol = solutions[0]
    if sol.status in ("converged", "cancelled") or len(prob.key_frames) < 2:
        return solutions
    hard = replace(prob, settings=replace(prob.settings, key_poses="hard"))
    pieces = solve_segments(hard, log, physics=physics, q_init=q_init, workers=workers)
    if all(p.status == "converged" for p in pieces):
        log.warning(f"frames {prob.frames[0]}..{prob.frames[-1]}: the program with soft key poses "
                    f"stopped ({sol.ipopt_status}, {sol.iterations} iterations); the segments were solved "
                    "with the key poses held (settings.key_poses = 'hard'), so the motion may kink into "
                    "the keyframes")
        for p in pieces:
            p.stats["hard_after_soft"] = {"ipopt_status": sol.ipopt_status, "iterations": sol.iterations,
                                          "seconds": round(sol.seconds, 3)}
        return pieces
    return solutions


def _split_failed_flights(prob, solutions, physics, log):
    """A segment joined across a keyframe in flight that failed: solve its pieces alone.

    One arc through a held key pose may be out of reach when the take-off the
    images show cannot launch it; the pieces then meet at the keyframe with
    continuous positions only (the velocity jump is reported), which is
    better than no motion.
    """
    sk = prob.split_keys()
    out = []
    for i, sol in enumerate(solutions):
        ka, kb = sk[i], sk[i + 1]
        if sol.status in ("converged", "cancelled") or kb - ka < 2:
            out.append(sol)
            continue
        pieces = []
        for k in range(ka, kb):
            log.check_cancelled()
            seg = prob.segment_between(k, k + 1, i)
            pieces.append(solve_relaxed(prob, seg, cancel=log.cancelled, physics=physics))
        if all(p.status == "converged" for p in pieces):
            keys = ", ".join(str(int(prob.key_frames[k])) for k in range(ka + 1, kb))
            log.warning(f"frames {prob.key_frames[ka]}..{prob.key_frames[kb]}: no single flight arc meets "
                        f"the key pose(s) at {keys} and the take-off; the pieces were solved apart (the "
                        "velocity jumps at those keyframes); check the key pose in the flight or the contacts "
                        "before it")
            for p in pieces:
                p.stats["split_from_flight"] = True
            out.extend(pieces)
        else:
            out.append(sol)
    return out


def _run(prob, jobs, workers, log, label):
    """Run ``_work(prob, i, *args)`` for every ``(i, args)``; results in segment order."""
    n_all = prob.n_segments
    results = [None] * n_all

    def describe(i, sol):
        a, b = prob.segment_frames(i)
        relaxed = sol.stats.get("relaxed")
        if relaxed and not relaxed["kept"]:
            log.info(f"frames {a}..{b}: the lighter pull on the limbs' swing did not converge "
                     f"({relaxed['ipopt_status']}); the firm pull's motion is kept")
        return (f"segment {i + 1}/{n_all}{label} (frames {a}..{b}): "
                f"{sol.status}, {sol.iterations} iterations, {sol.seconds:.2f} s")

    total = len(jobs)
    if workers == 1 or total == 1:
        for k, (i, args) in enumerate(jobs):
            log.check_cancelled()
            sol = _work(prob, i, *args, cancel=log.cancelled)
            results[i] = sol
            if sol.status == "cancelled":
                raise Cancelled("cancelled by the user")
            log.progress((k + 1) / total, describe(i, sol))
        return results
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(method)
    event = ctx.Event()
    order = sorted(jobs, key=lambda j: -(prob.segment_frames(j[0])[1] - prob.segment_frames(j[0])[0]))
    done = 0
    procs = min(workers, total)
    # the processes share the cores: each maps its frames on its share of them
    threads = max(1, framemodel.map_threads() // procs)
    with ProcessPoolExecutor(max_workers=procs, mp_context=ctx,
                             initializer=_init_worker, initargs=(event, threads)) as pool:
        futures = {pool.submit(_work, prob, i, *args): i for i, args in order}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            if log.cancelled():
                event.set()
            for fut in finished:
                i = futures[fut]
                results[i] = fut.result()
                done += 1
                log.progress(done / total, describe(i, results[i]))
        if event.is_set():
            raise Cancelled("cancelled by the user")
    return results


def velocity_jumps(prob, solutions, dofs=None):
    """Largest velocity difference across each interior keyframe (rad/s or m/s), over
    ``dofs`` (``DOF_NAMES`` indices; default all)."""
    cols = slice(None) if dofs is None else list(dofs)
    return [float(np.max(np.abs(a.qd[-1, cols] - b.qd[0, cols]))) for a, b in zip(solutions[:-1], solutions[1:])]
