"""Relax the pull on the limbs' swing once the basin is found.

Every dof is pulled towards the key poses' linear interpolation
(``Settings.prior_weight``), which settles what the images and physics leave
free.  But over a segment a gait cycle long the interpolation of two key
poses at the same phase says "no swing", and the pull holds the arms and
the swinging leg back where the images, seen along the viewing rays, cannot
tell a forward swing from a backward one.  A lighter pull on the limbs'
flexion (``Settings.swing_prior_weight``, ``problem.SWING_BONES``) lets the
images move them; from a cold start, though, it also lets a segment of a
recording the physics model cannot follow fall into another basin (the
DeepMimic run on exact tracks: 10.9 cm against 5.4).

So a segment solved from a cold start (:func:`solve_relaxed`, what the
segment pool runs) is solved first with the firm pull
(``problem.firm_settings``), then again from that solution with the light
one, with a re-solve's warm-start options (``resolve.WARM_IPOPT``, at most
``RELAX_MAX_ITER`` iterations); the relaxed solution is kept when it
converged, else the firm one.  Every solve from a previous solution (a
loosened segment, the velocity pass, refit's held pass, a refinement
re-solve) starts in a basin already found and uses the light pull at once.

With ``Settings.relaxed_accel_factor`` below 1 (an option; the default is 1) the
relaxed pass smooths less as well: its acceleration weight is ``accel_weight`` x
the factor, tried first for at most ``SMOOTHER_MAX_ITER`` iterations, then the
light pull alone.  A kept solution says its weight in ``stats["accel_weight"]``,
and the solves from it (the velocity pass, a refinement re-solve) use that
weight again; the loosening (``discrepancy.py``) leaves a segment alone that is
already as light as it would make it.

Measured: docs/design/interpolation.md, "The swing pull, relaxed".
"""

from dataclasses import replace

from .problem import firm_settings

__all__ = ["relaxing", "firm_problem", "relaxed_settings", "solve_relaxed", "relaxed_ipopt_options",
           "RELAX_MAX_ITER", "SMOOTHER_MAX_ITER"]

# A relaxed re-solve starts at the firm optimum; one that needs more than this is
# wandering (measured with a first version that relaxed after the loosening: CMU 01_01's
# last segment of table 1, seed 2, stopped at 150 iterations after 13 s, not converged).
# 60, not session 13's 40: the DeepMimic walk of table 1, seed 1, relaxes in 30 iterations
# here but in 42 with numpy 1.24 and scipy 1.15 (Blender 4.2's; `make test-compat`), where 40
# kept the firm motion, 3.81 against 3.11 cm; table 1 is otherwise the same to 0.01 cm.
RELAX_MAX_ITER = 150
# The relaxed pass with the lighter smoothing as well (a flying actor's): one that needs more
# is wandering, and the light pull alone is tried instead (measured on table 1's CMU 01_01,
# exact tracks, seed 0: the last segment's ran to 150 iterations, 10 s, not converged, where
# the light pull alone converges in 19)
SMOOTHER_MAX_ITER = 50


def relaxing(settings):
    """True when ``settings`` ask for the firm pass before the light one.

    Not without the image term (nothing else tells the swing or the limbs' shape)
    nor when the light pull is the firm one and the acceleration weight stays.
    """
    w = settings.swing_prior_weight
    lighter_swing = w is not None and float(w) != float(settings.prior_weight)
    smoother = settings.accel_weight is not None and float(settings.relaxed_accel_factor) != 1.0
    return settings.image_weight > 0 and (lighter_swing or smoother)


def relaxed_settings(settings):
    """``settings`` of the relaxed pass: the acceleration weight times
    ``relaxed_accel_factor`` (the light pull on the swing is ``settings``' own)."""
    if settings.accel_weight is None:
        return settings
    weight = float(settings.accel_weight) * float(settings.relaxed_accel_factor)
    return replace(settings, accel_weight=weight, relaxed_accel_factor=1.0)


def firm_problem(prob):
    """``prob`` with the firm pull on the swing (the first pass)."""
    return replace(prob, settings=firm_settings(prob.settings))


def relaxed_ipopt_options():
    """IPOPT options of a relaxed re-solve: a warm start's (``resolve.WARM_IPOPT``), at most
    ``RELAX_MAX_ITER`` iterations, ended by the first settled one."""
    from .resolve import WARM_IPOPT
    # one settled iteration ends it, not a warm re-solve's two: the relaxed pass moves little
    # (measured on the speed benchmark's 20-frame CMU segment: 4 -> 3 iterations, 0.30 -> 0.25 s,
    # table 1's walk, jump and run at seed 0 the same to 0.01 cm)
    # (WARM_IPOPT's bound push of 1e-6 keeps the firm solution feasible: with IPOPT's 1e-2
    # the relaxed pass of CMU 01_01's last segment in table 1, seed 0, started 3e-2 off its
    # constraints and wandered for 40 iterations; now it converges in 18)
    return dict(WARM_IPOPT, max_iter=RELAX_MAX_ITER, acceptable_iter=1)


def solve_relaxed(prob, seg, q_init=None, cancel=None, physics=True, end_velocities=(None, None),
                  ipopt_options=None):
    """Solve ``seg`` from a cold start: firm pull on the swing, then the light one.

    Parameters
    ----------
    prob : ActorProblem
        With the light pull (``settings.swing_prior_weight``) and the firm
        acceleration weight; when :func:`relaxing` is False, one
        ``solve_segment`` with these settings.
    seg : Segment
    q_init, cancel, physics, end_velocities, ipopt_options
        As ``transcription.solve_segment`` (the options apply to the firm pass).

    Returns
    -------
    SegmentSolution
        The relaxed solution when it converged, else the firm one (also when
        the firm pass itself failed or was cancelled).  ``stats["relaxed"]``
        says whether the relaxed pass was kept, its status, iterations and
        time; a kept solution's ``iterations`` and ``seconds`` count both
        passes and it carries the firm pass's other ``stats``, and
        ``stats["accel_weight"]`` when its acceleration weight was not
        ``settings.accel_weight``.  A firm solution
        returned keeps the firm program's ``stats["objective"]``, which is
        higher than the light program's at the same motion (the "auto" start
        compares objectives: such a segment loses a tie).
    """
    from .transcription import SegmentProgram, solve_segment
    if not relaxing(prob.settings):
        return solve_segment(prob, seg, q_init=q_init, cancel=cancel, physics=physics,
                             end_velocities=end_velocities, ipopt_options=ipopt_options)
    program = SegmentProgram(firm_problem(prob), seg, q_init=q_init, physics=physics,
                             end_velocities=end_velocities)
    firm = program.solve(cancel=cancel, ipopt_options=ipopt_options)
    if firm.status != "converged":
        return firm
    # the lighter smoothing first; where it wanders, the light pull alone
    tries = []
    smoother = relaxed_settings(prob.settings)
    if smoother.accel_weight != prob.settings.accel_weight:
        tries.append((smoother, SMOOTHER_MAX_ITER))
    if relaxing(replace(prob.settings, relaxed_accel_factor=1.0)):      # the swing is lighter
        tries.append((prob.settings, RELAX_MAX_ITER))
    failed = []
    for settings, max_iter in tries:
        # the same program with the light pull, not built again
        if not program.reweight(settings):
            program = SegmentProgram(replace(prob, settings=settings), seg, q_init=q_init, physics=physics,
                                     end_velocities=end_velocities)
        light = program.solve(x_init=firm.x, cancel=cancel,
                              ipopt_options=dict(relaxed_ipopt_options(), max_iter=max_iter))
        if light.status == "cancelled":
            return light
        note = {"kept": light.status == "converged", "status": light.status,
                "ipopt_status": light.ipopt_status, "iterations": int(light.iterations),
                "seconds": round(float(light.seconds), 3)}
        if settings.accel_weight != prob.settings.accel_weight:
            note["accel_weight"] = float(settings.accel_weight)
        if light.status == "converged":
            break
        failed.append((note, light.seconds))
    else:
        firm.stats["relaxed"] = dict(note, kept=False, tried=[n for n, _ in failed[:-1]])
        firm.seconds += sum(t for _, t in failed)
        return firm
    for key, value in firm.stats.items():
        light.stats.setdefault(key, value)
    if "accel_weight" in note:
        light.stats["accel_weight"] = note["accel_weight"]
    light.stats["relaxed"] = dict(note, tried=[n for n, _ in failed])
    light.seconds += firm.seconds + sum(t for _, t in failed)
    light.iterations += firm.iterations + sum(n["iterations"] for n, _ in failed)
    return light
