"""Key poses refitted by the segments around them (``Settings.key_poses == "refit"``).

Key poses from the keyframe stage sit centimetres off the path the tracked
frames imply (mostly along the camera ray), and held exactly the motion kinks
into every keyframe: on the OpenSim walk that is most of a vertical ground
force error of 140 % body weight (docs/design/opensim-benchmark.md).  The
whole-clip program with soft key poses (``"soft"``) removes the kinks but is
one sequential program, several times slower.  Refit keeps the segments
apart:

1. every segment between consecutive keyframes is solved on its own (in
   parallel), its key poses, ends included, priors around the estimates
   (``ActorProblem.soft_segments``, the widths of ``Settings.key_*``), so
   each end moves to where its own frames and physics put it; a segment
   that then reprojects poorly is solved again from the images' start
   (``init.propagated_motion``), as held key poses are (``init.py``'s
   ``"auto"``), and the lower objective is kept;
2. each key pose becomes the mean of the poses its segments gave it (at the
   clip's planted first and last keyframes, which one segment reaches, the
   estimate is the second vote: ``with_planted_ends``), then is fitted to its
   frame's observations with its feet at the places step 1 solved
   (``solved_places``, ``fit_to_places``: the mean alone does not keep a foot
   where both segments put it);
3. the segments are solved again holding those key poses, from step 1's
   solution (warm-started as a re-solve is): the motion is continuous at
   the keyframes and meets the contacts there, as with held key poses.

Step 1 is capped (``FIRST_PASS_MAX_ITER``): a segment that stopped there
still votes, one that failed does not; a key pose no segment reached stays
as estimated.  When the refitted key poses contradict
a contact (``problem.with_key_poses`` raises), the estimates are held
instead, with a warning.
"""

from dataclasses import replace

import numpy as np

from .. import names
from ..skeleton import forward_kinematics

from .init import solve_auto, solve_with_start
from .layout import Layout, initial_guess
from .problem import G, ProblemError, firm_settings, with_key_poses
from .resolve import WARM_IPOPT, _frame_observations, fit_key_pose
from .discrepancy import loosen_over_smoothed
from .solve import _run, default_workers, solve_segments

__all__ = ["solve_refit", "consensus_key_poses", "consensus_key_forces", "first_pass_settings",
           "with_planted_ends"]

# step 1 only has to move the ends: 10 iterations at a 1e-3 relative objective change
# instead of 40 at 1e-4 took the 100-frame CMU clip of benchmarks/interpolation.py from
# 4.9 to 3.5 s, with the OpenSim walk's GRF 61.8 -> 60.6 % BW and table 1 with estimated
# key poses within 0.07 cm
FIRST_PASS_MAX_ITER = 10
FIRST_PASS_OBJECTIVE_TOL = 1e-3
VOTING = ("converged", "not_converged")
SOLE_TOLERANCE_M = 0.002


def consensus_key_poses(prob, solutions):
    """Mean pose at every keyframe over the solutions that contain it (``VOTING`` statuses).

    Parameters
    ----------
    prob : ActorProblem
    solutions : list of SegmentSolution

    Returns
    -------
    key_q : ndarray (K, 37)
        ``prob.key_q`` where no voting solution covers a keyframe.
    votes : ndarray of int (K,)
        How many solutions each key pose was averaged over.
    """
    key_q = prob.key_q.copy()
    votes = np.zeros(len(prob.key_frames), np.int64)
    sums = np.zeros_like(key_q)
    for sol in solutions:
        if sol.status not in VOTING:
            continue
        first = int(sol.frames[0])
        for k, f in enumerate(prob.key_frames):
            i = int(f) - first
            if 0 <= i < len(sol.frames):
                sums[k] += sol.q[i]
                votes[k] += 1
    moved = votes > 0
    key_q[moved] = sums[moved] / votes[moved, None]
    return key_q, votes


def consensus_key_forces(prob, solutions):
    """Mean total contact force at every interior keyframe over the solutions that end there.

    Two segments meet at an interior keyframe and each ends with its own force there
    (its own centre-of-mass acceleration; measured on the OpenSim walk's full trial:
    0.94 against 1.88 body weights at frame 105, the plates 1.14): drawn to their mean
    in the held pass, the ground force has no step at the keyframes.

    Parameters
    ----------
    prob : ActorProblem
    solutions : list of SegmentSolution

    Returns
    -------
    dict
        Keyframe number -> ndarray (3,), units of ``m g`` (``ActorProblem.key_forces``);
        interior keyframes that a ``VOTING`` solution reaches.
    """
    mg = prob.mass_kg * G
    sums, votes = {}, {}
    interior = {int(f) for f in prob.key_frames[1:-1]}
    for sol in solutions:
        if sol.status not in VOTING:
            continue
        for i in (0, len(sol.frames) - 1):
            f = int(sol.frames[i])
            if f not in interior:
                continue
            F = sol.forces[i].sum(axis=0) + sum((v[i] for v in sol.fixed_forces.values()), np.zeros(3))
            sums[f] = sums.get(f, 0.0) + F / mg
            votes[f] = votes.get(f, 0) + 1
    return {f: sums[f] / votes[f] for f in sums}


def _motion(prob, solutions, key_q):
    """Step 1's motion over all frames, the key poses at the keyframes (a starting motion)."""
    q = np.empty((prob.n_frames, prob.key_q.shape[1]))
    covered = np.zeros(prob.n_frames, bool)
    for sol in solutions:
        a = prob.index(sol.frames[0])
        q[a:a + len(sol.frames)] = sol.q
        covered[a:a + len(sol.frames)] = True
    if not covered.all():
        return None
    for k, f in enumerate(prob.key_frames):
        q[prob.index(f)] = key_q[k]
    return q


def _footprints(prob):
    """Contact phases that must keep one rigid foot's places: ground phases of one side
    that overlap in time (transitively), each fixed phase alone.

    Returns
    -------
    list of list of (str, int)
        ``("ground" | "fixed", index)`` groups.
    """
    side = {i: ph.point[-2:] for i, ph in enumerate(prob.ground)}
    groups, seen = [], set()
    for i in range(len(prob.ground)):
        if i in seen:
            continue
        group, todo = [], [i]
        while todo:
            g = todo.pop()
            if g in seen:
                continue
            seen.add(g)
            group.append(("ground", g))
            pg = prob.ground[g]
            todo += [h for h, ph in enumerate(prob.ground) if h not in seen and side[h] == side[g]
                     and max(ph.start, pg.start) <= min(ph.end, pg.end)]
        groups.append(group)
    return groups + [[("fixed", i)] for i in range(len(prob.fixed))]


def solved_places(prob, solutions):
    """Place of every ground and fixed contact phase, as step 1 solved it.

    A foot's overlapping phases (heel and ball, ``ankle.X`` / ``toe.X``) form one
    footprint, and all its places are taken from the one voting solution that
    holds most of the footprint's frames: places from two programs need not fit
    one rigid foot (the heel's from one segment and the ball's from the next made
    the ball slide 1-2 cm when the heel lifted).

    Returns
    -------
    dict
        ``("ground" | "fixed", index into prob.ground / prob.fixed) -> xyz (3,)``.
    """
    solved = {}           # (kind, i) -> {solution index: xyz}
    for si, sol in enumerate(solutions):
        if sol.status not in VOTING:
            continue
        a, b = int(sol.frames[0]), int(sol.frames[-1])
        for kind, phases, places in (("ground", prob.ground, sol.targets[0]),
                                     ("fixed", prob.fixed, sol.targets[1])):
            inside = [i for i, ph in enumerate(phases) if max(ph.start, a) <= min(ph.end, b)]
            if len(inside) == len(places):
                for i, x in zip(inside, places):
                    solved.setdefault((kind, i), {})[si] = np.asarray(x, float)
    out = {}
    for group in _footprints(prob):
        frames = {}
        for key in group:
            ph = (prob.ground if key[0] == "ground" else prob.fixed)[key[1]]
            for si in solved.get(key, {}):
                a, b = int(solutions[si].frames[0]), int(solutions[si].frames[-1])
                frames[si] = frames.get(si, 0) + min(ph.end, b) - max(ph.start, a) + 1
        if not frames:
            continue
        best = max(frames, key=frames.get)
        for key in group:
            if best in solved.get(key, {}):
                out[key] = solved[key][best]
    return out


def with_planted_ends(prob, key_q, votes, places):
    """The estimate as a second vote at the clip's planted end keyframes.

    An interior key pose is the mean of two segments' poses; the clip's first and last
    are one segment's, free to slide along the camera rays where its frames do not pin
    them, while the keyframe stage placed them with the other keyframes' contacts.  At
    an end keyframe with a contact at its frame and one vote, the key pose becomes the
    mean of the estimate and that vote, and the contact places the mean of the
    estimate's and step 1's; each ground place moves its whole footprint
    (``_footprints``) with it along the floor, so the foot's other places stay one rigid
    foot away (the heel moved alone made the generated walk's ball slide 1.04 mm).  A
    footprint planted at both ends moves by half the mean of the two estimates' offsets.

    Measured over ``benchmarks/interpolation.py --quick --estimated-keys`` (seeds 0-5):
    the mean 3D error 7.81 -> 7.01 cm (the run 13.4 -> 10.9); the estimate alone at
    those ends 6.97, but with the jump 0.2-0.7 cm worse and one ``contact_off_floor``.

    Parameters
    ----------
    prob : ActorProblem
        Its key poses are the estimates.
    key_q : ndarray (K, 37)
        The consensus (``consensus_key_poses``).
    votes : ndarray of int (K,)
    places : dict
        ``solved_places``.

    Returns
    -------
    key_q : ndarray (K, 37)
    places : dict
    planted : list of int
        The keyframes (indices into ``prob.key_frames``) that took the estimate's vote.
    """
    key_q, places = key_q.copy(), dict(places)
    groups = _footprints(prob)
    planted, offsets = [], {}      # footprint -> the estimates' offsets from its place
    for k in sorted({0, len(prob.key_frames) - 1}):
        f = int(prob.key_frames[k])
        at_f = [(kind, i) for kind, phases in (("ground", prob.ground), ("fixed", prob.fixed))
                for i, ph in enumerate(phases) if ph.start <= f <= ph.end]
        if votes[k] != 1 or not at_f:
            continue
        planted.append(k)
        key_q[k] = 0.5 * (prob.key_q[k] + key_q[k])
        X = forward_kinematics(prob.key_q[k], prob.lengths)
        for g, group in enumerate(groups):
            # the footprint follows its first phase at this frame: one rigid foot
            key = next((key for key in sorted(group) if key in at_f and key in places), None)
            if key is not None:
                ph = (prob.ground if key[0] == "ground" else prob.fixed)[key[1]]
                offsets.setdefault(g, []).append(X[names.POINT_INDEX[ph.point]] - places[key])
    for g, offs in offsets.items():
        shift = 0.5 * np.mean(offs, axis=0)
        if groups[g][0][0] == "ground":
            shift[2] = 0.0      # a ground place stays on its sole's height
        for key in groups[g]:
            if key in places:
                places[key] = places[key] + shift
    return key_q, places, planted


def fit_to_places(prob, capture_actor, key_q, places):
    """Each key pose fitted to its frame's observations with its contact points at
    ``places`` (``solved_places``), the bone lengths held.

    The mean of two segments' end poses does not keep a foot where both put it:
    a ball held at the place one segment solved and a heel at another's slid
    1-2 cm when the heel lifted (the generated walk of tools/demo.py).
    """
    out = key_q.copy()
    for k, f in enumerate(prob.key_frames):
        contacts = []
        for kind, phases in (("ground", prob.ground), ("fixed", prob.fixed)):
            for i, ph in enumerate(phases):
                if ph.start <= f <= ph.end and (kind, i) in places:
                    contacts.append((names.POINT_INDEX[ph.point], places[(kind, i)]))
        obs = _frame_observations(capture_actor, int(f), prob.settings)
        if not contacts or not obs:
            continue
        i = prob.index(f)
        cam = (prob.cam_R[i], prob.cam_t[i], float(prob.cam_f[i]), prob.cam_c[i])
        q, _ = fit_key_pose(key_q[k], prob.lengths, cam, obs, contacts)
        # a sole the fit put into the floor is held on it (the fit has no inequalities;
        # measured: 15 mm into the floor on the DeepMimic walk without this)
        X = forward_kinematics(q, prob.lengths)
        held = {j for j, _ in contacts}
        sunk = []
        for point in names.FOOT_CONTACT_POINTS:
            j = names.POINT_INDEX[point]
            h = prob.sole_height(point)
            if j not in held and X[j, 2] < h - SOLE_TOLERANCE_M:
                sunk.append((j, np.array([X[j, 0], X[j, 1], h])))
        if sunk:
            q, _ = fit_key_pose(q, prob.lengths, cam, obs, contacts + sunk)
        out[k] = q
    return out


def _held_start(loose, held, i, first, q_i):
    """Step 3's starting vector of segment ``i``: step 1's solution in the held layout.

    The interior controls, the forces and the contact places no key pose fixes are
    step 1's; the end controls are the refitted key poses.  None (start from
    ``q_i`` alone) when step 1 did not solve this segment or its layout differs.
    """
    a, b = held.segment_frames(i)
    sol = next((s for s in first if int(s.frames[0]) == a and int(s.frames[-1]) == b), None)
    if sol is None or sol.status not in VOTING:
        return None
    seg_h, seg_s = held.segment(i), loose.segment(i)
    lay_h, lay_s = Layout(seg_h, held.dt, held.settings), Layout(seg_s, loose.dt, loose.settings)
    if lay_h.n_force != lay_s.n_force or len(lay_h.groups) != len(lay_s.groups) or len(sol.x) != lay_s.nx:
        return None
    x = initial_guess(held, seg_h, lay_h, q_i)
    for (_, nc_h, *_r, idx_h), (_, nc_s, *_q, idx_s) in zip(lay_h.groups, lay_s.groups):
        if nc_h != nc_s:
            return None
        x[idx_h[1:-1]] = sol.x[idx_s[1:-1]]
    x[lay_h.n_ctrl:lay_h.n_ctrl + lay_h.n_force] = sol.x[lay_s.n_ctrl:lay_s.n_ctrl + lay_s.n_force]
    for h, s_ in list(zip(lay_h.ground_target, lay_s.ground_target)) + \
            list(zip(lay_h.fixed_target, lay_s.fixed_target)):
        if h is not None and s_ is not None:
            x[h] = sol.x[s_]
    for h, s_ in zip(lay_h.distance_var, lay_s.distance_var):
        if h is not None and s_ is not None:
            x[h] = sol.x[s_]
    return x


def first_pass_settings(settings):
    """The settings of step 1 (the segments apart, their key poses as priors).

    No velocity pass: its ends are about to move.  No soft contact ends either: measured
    with the keyframe stage's key poses (table 1, noise seeds 0-2), soft ends in this pass
    sent the DeepMimic walk of seed 1 to a wrong basin (10.4 cm, ``contact_off_floor``);
    in step 3 only, every motion and seed came out as good or better.  Nor does a take-off's
    ball roll onto its toes (``Settings.toe_roll_s``): in this pass it sent table 1's jump of
    seed 0 to 9.63 cm (6.46 without), its flight keyframe refitted 20 cm off.  The limbs' swing
    is pulled firmly (``problem.firm_settings``): step 3, warm from here, relaxes it
    (``relax.py``).  The acceleration weight stays firm in both steps, whatever
    ``relaxed_accel_factor`` says: measured with the keyframe stage's key poses (table 1,
    seed 0) and the factor 0.2 on the actors that fly, step 3 at the relaxed weight gave
    CMU 4.89 -> 4.94 cm, the jump 6.84 -> 6.79, the run and the walk the same.
    """
    return replace(firm_settings(settings), continuity="position", contact_soft_ends_s=0.0, toe_roll_s=0.0,
                   relaxed_accel_factor=1.0,
                   max_iter=min(settings.max_iter, FIRST_PASS_MAX_ITER),
                   objective_tol=FIRST_PASS_OBJECTIVE_TOL)


def solve_refit(prob, capture_actor, log, physics=True):
    """Solve ``prob`` with key poses refitted by their segments (see the module).

    Parameters
    ----------
    prob : ActorProblem
        Its key poses are the estimates.
    capture_actor : formats.Actor
        The capture's actor (its contacts, to place them at the new key poses).
    log : Log
    physics : bool

    Returns
    -------
    prob : ActorProblem
        The problem the motion was solved with (the refitted key poses, held).
    solutions : list of SegmentSolution
        Its segments; ``stats["refit"]`` holds step 1's status, iterations, time and
        start (``"linear"``, or ``"propagated"`` where it was solved again) and how
        far the key pose at the segment's start moved (m, rad).

    Raises
    ------
    Cancelled
        The user cancelled.
    """
    loose = replace(prob, soft_segments=True, settings=first_pass_settings(prob.settings))
    # a segment far from its images after step 1 (the run of table 1 from its linear start:
    # 7.6 px) is solved again from the images' start, as held key poses are (init.py)
    first = solve_auto(loose, log.sub(0.0, 0.5), physics, solve_segments, capped=True)
    key_q, votes = consensus_key_poses(prob, first)
    key_q, places, planted = with_planted_ends(prob, key_q, votes, solved_places(prob, first))
    key_q = fit_to_places(prob, capture_actor, key_q, places)
    try:
        held = with_key_poses(prob, capture_actor, key_q)
    except ProblemError as e:
        log.warning(f"actor {prob.name!r}: the key poses refitted by their segments contradict a contact "
                    f"({e}); the key poses were held as estimated")
        return prob, solve_with_start(prob, log.sub(0.5, 1.0), physics, solve=solve_segments)
    if held.settings.force_rate_weight:
        held = replace(held, key_forces=consensus_key_forces(prob, first))
    q0 = _motion(prob, first, key_q)
    # positions only meet at the keyframes: holding the consensus velocity there too made
    # the procedural jump of tests/solvers/test_refit.py 4.9 -> 8.1 cm worse (the two
    # segments' end velocities differ by up to 10 rad/s; their mean suits neither)
    final = None
    if q0 is not None:
        jobs = []
        for i in range(held.n_segments):
            a, b = held.segment_frames(i)
            q_i = q0[held.index(a):held.index(b) + 1]
            x_i = _held_start(loose, held, i, first, q_i)
            # from step 1's solution the warm-start options of a re-solve apply (resolve.py)
            jobs.append((i, (physics, q_i, x_i, (None, None), None if x_i is None else WARM_IPOPT)))
        final = _run(held, jobs, default_workers(held.n_segments, held.settings), log.sub(0.5, 1.0),
                     " (key poses refitted)")
    if final is None or any(s.status != "converged" for s in final):
        # the refitted start can be a poor one where step 1 failed: the usual starts
        final = solve_with_start(held, log.sub(0.5, 1.0), physics, solve=solve_segments)
    else:
        final = loosen_over_smoothed(held, final, log, physics)
    moved = key_q - prob.key_q
    by_start = {int(s.frames[0]): s for s in first}
    for s in final:
        k = int(np.searchsorted(prob.key_frames, int(s.frames[0])))
        one = by_start.get(int(s.frames[0]))
        s.stats["refit"] = {
            "first_pass": None if one is None else {"status": one.status, "iterations": one.iterations,
                                                    "seconds": round(one.seconds, 3),
                                                    "start": (one.stats.get("start") or {}).get("kept", "linear")},
            "votes": int(votes[k]),
            # its end keyframes where the estimate counted as a second vote (with_planted_ends)
            "estimate_voted_at": [int(prob.key_frames[j]) for j in planted
                                  if int(prob.key_frames[j]) in (int(s.frames[0]), int(s.frames[-1]))],
            "root_moved_m": float(np.linalg.norm(moved[k, :3])),
            "angles_moved_rad_max": float(np.max(np.abs(moved[k, 3:]))),
        }
    return held, final
