"""The interpolation problem of one actor: what is known, the weights, the contacts.

:func:`build_problem` gathers from the capture and the keyframe result
everything the transcription needs, as arrays over the frames from the first
to the last keyframe: key poses, bone lengths, inertial parameters, sole
heights, the camera at every frame, the 2D observations with their weights,
and the contact schedule (which foot point touches the ground at which frame,
where, and which stationary or distance constraints hold).

It also runs the checks that can be made before solving and that name what
the user should fix (:class:`ProblemError` with a status code):

``contact_off_floor``  a key pose puts a sole in ground contact far above
                       (or below) the floor;
``contact_moves``      the key poses inside one contact phase put its point
                       at different places (it must stay still);
``flight_too_long``    frames with no contact at all last longer than any
                       human flight (gravity would need the centre of mass to
                       rise higher than a jump can).

Contact points: a ground contact of ``ankle.*`` is the heel, ``toe.*`` the
ball of the foot; the sole lies straight below the point (world vertical) at
the sole height, so a contact point in touch sits at ``z = sole height``.
A contact phase that contains a keyframe (inside or at its ends) takes its
location from the key pose; one without keyframe lies inside a single segment
and its location is a variable of that segment's program.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from .. import names
from ..errors import SolveError
from ..skeleton import DOF_NAMES, N_DOFS, forward_kinematics
from ..skeleton.definition import (DEFAULT_BONE_LENGTHS_M, REFERENCE_HEIGHT_M,
                                   default_sole_heights)
from . import framemodel

__all__ = ["Settings", "ProblemError", "GroundPhase", "FixedPhase", "DistancePhase",
           "ActorProblem", "Segment", "build_problem", "SOURCES", "FOOT_POINTS"]

SOURCES = ("key", "track", "drag")
FOOT_POINTS = names.FOOT_CONTACT_POINTS          # ankle.L, toe.L, ankle.R, toe.R
_P = names.POINT_INDEX
G = 9.81
KEY_POSE_MODES = ("auto", "hard", "refit", "soft")
# the dofs that move a limb or the spine out of its swing plane, by their last name part
# (Settings.out_of_plane_prior_weight)
OUT_OF_PLANE_DOFS = ("abduct", "twist", "bend", "toe_out")
# the shoulder girdle's dofs, by their last name part (Settings.clavicle_prior_weight)
CLAVICLE_DOFS = ("elevate", "protract")
# a stated ball height this far (m) above the bare foot's says the actor wears shoes
# (tip_fraction); the recorded subjects' shoes stand 3.0 / 5.7 cm above it
SHOD_BALL_M = 0.01
# the limbs whose flexion is their swing (Settings.swing_prior_weight)
SWING_BONES = ("humerus", "radius", "femur", "tibia")
# Settings.contact_soft_ends_s's default
SOFT_ENDS_S = 0.03
# A contact labelled to a held key pose whose foot has already lifted there (a heel-off
# labelled to the keyframe: table 1's walk holds its heel 4.3 cm up on its last key pose)
# was lifting before it: a point held more than ROLL_LIFT_M (m) above its rest on the
# phase's last frame gets the ROLL_S (s; Settings.contact_roll_off_s's
# default) before it soft, a heel there rolling about its
# ball (docs/design/interpolation.md, "A rolling heel before a lifted key pose").
ROLL_LIFT_M = 0.01
ROLL_S = 0.10
# Settings.toe_roll_s's default: how long before a take-off a ball rolls up about its toe tip
TOE_ROLL_S = 0.10
# A foot point on a held key pose at one of its phase's ends counts for where it rests
# when it is the foot's pivot there and less than this (m) above its stated sole
# (_pivot_heights)
PIVOT_REST_M = 0.01
# each foot's force rate beside the total's, as a share of its weight (Settings.foot_force_rate_share)
FOOT_FORCE_RATE_SHARE = 0.1
# Settings.force_rate_weight's default for an actor that is never in the air (walking,
# standing; docs/design/interpolation.md, "The force rate for grounded motion")
GROUNDED_FORCE_RATE = 10.0
# Settings.accel_weight's default for an actor that flies, and for one that never does
# (whose centre of mass the force rate already smooths; same note).  The flier's was 3000
# until its forces spread over the stance (FLIGHT_FORCE_WEIGHT); then 1000 was better on
# table 1's fliers and the Rajagopal run (docs/design/interpolation.md, "Session 29: a
# lighter acceleration weight for fliers")
ACCEL_WEIGHT = 1000.0
GROUNDED_ACCEL_WEIGHT = 100.0
# Settings.force_weight's default for an actor that flies, and for one that never does
# (docs/design/interpolation.md, "Session 28: a flying actor's forces spread over its stance")
FLIGHT_FORCE_WEIGHT = 30.0
GROUNDED_FORCE_WEIGHT = 1e-3
# Settings.soft_end_weight's default for an actor that flies, and for one that never does:
# against the heavier force weight a lifting point's gap must cost more, or the per-point
# squared force splits the load onto it (same note).  1e4 and 1e5 for every actor, with the
# light force weight, made table 1 with estimated key poses worse (the jump 8.97, 16.7 cm)
FLIGHT_SOFT_END_WEIGHT = 3e4
GROUNDED_SOFT_END_WEIGHT = 1e3
# Settings.shoulder_torque_factor's default for an actor that never flies: its shoulders'
# torques weighed on the arm's own scale, not the body's (docs/design/interpolation.md,
# "Session 29: a walker's arms swing as pendulums"); 1 for one that flies
GROUNDED_SHOULDER_TORQUE_FACTOR = 2000.0
# the bones whose joint torques Settings.shoulder_torque_factor weighs
SHOULDER_BONES = ("humerus",)
# a fixed contact on one of these points loads the arm: its shoulder torques carry the body
ARM_POINTS = ("shoulder.L", "elbow.L", "wrist.L", "shoulder.R", "elbow.R", "wrist.R")


def _finite_nonneg(value, none_ok=False):
    """Whether a setting is a finite number >= 0 (or None where ``none_ok``)."""
    if value is None:
        return none_ok
    return isinstance(value, (int, float)) and 0 <= float(value) < float("inf")


@dataclass(frozen=True)
class Settings:
    """Weights and options of the interpolation.

    Attributes
    ----------
    mu : float
        Friction coefficient of the ground (friction cone of four basis vectors).
    source_weights : dict
        Weight of each observation source; ``drag`` (the user's corrections)
        above ``track``.  Multiplied by each observation's own ``weight``.
    robust : {"cauchy", "geman_mcclure", "l2"}
        Kernel of the reprojection term.
    robust_scale_px : float
        Residual (px) where the robust kernel starts to flatten.
    noise_px : float
        Expected pixel noise; the image term is measured in units of it.
    image_weight : float
        Scale of the image term (0: physics and smoothness alone, the
        paper's "without the image term" comparison).
    torque_weight : float
        lambda_1, on the squared joint torques in units of ``m g`` x 1 m.
    accel_weight : float or None
        lambda_2, on the squared accelerations in units of 1 rad (m) per frame^2.
        None (the default): ``ACCEL_WEIGHT`` for an actor that flies,
        ``GROUNDED_ACCEL_WEIGHT`` for one whose contacts leave no frame in the
        air and whose force rate is on (:meth:`for_flights`): there the force
        rate smooths the centre of mass, and the lighter weight lets the images
        shape the limbs (measured in
        session 6, rate 10: table 1's walk 5.74 -> 4.66 cm, the OpenSim walk's
        full trial 7.0 -> 6.5 % body weight, with held key poses 14.7 -> 7.7 %).
    shoulder_torque_factor : float or None
        Multiplies ``torque_weight`` on the shoulders' torques (``SHOULDER_BONES``).
        ``torque_weight`` is in units of the whole body's ``m g`` x 1 m, where an
        arm's own weight makes about 1/80 of it: the arms then swing at next to no
        cost in torque, so where the images cannot tell an arm's depth (swinging
        along the viewing rays) the pull to the key poses' interpolation decides, and
        it holds the arm forward through a gait cycle that swings it back.  None (the
        default): ``GROUNDED_SHOULDER_TORQUE_FACTOR`` (2000) for an actor that never
        flies, whose arms swing largely as pendulums, 1 for one that flies, whose
        arms pump, or whose arm holds a fixed contact (a hand on a bar or a wall:
        there the shoulder carries the body) (:meth:`for_flights`).  Measured (docs/design/interpolation.md,
        "Session 29: a walker's arms swing as pendulums"; table 1's walk with true
        key poses, noise seeds 0-9): 3.10 -> 2.41 cm (the wrists 7.0 / 5.3 -> 2.5 /
        2.7 cm); on the actors that fly (a ``/tmp`` switch) at 300 CMU / jump / run
        2.10 / 1.99 / 4.01 -> 2.13 / 2.19 / 4.30, at 3000 2.37 / 2.53 / 6.83.
    force_weight : float or None
        Weight on the squared contact forces (their friction-basis coefficients,
        units of ``m g``).  None (the default): ``FLIGHT_FORCE_WEIGHT`` (30) for an
        actor that flies, ``GROUNDED_FORCE_WEIGHT`` (1e-3, which only makes the
        split among the basis vectors unique) for one that never does
        (:meth:`for_flights`).  Minimum torque alone puts a runner's or a jumper's
        load where a straight leg takes it for free: one-frame spikes of 4-5 body
        weights at landings and take-offs, next to stance frames with no force at
        all.  The heavier weight spreads the same impulse over the stance.
        Measured (docs/design/interpolation.md, "Session 28: a flying actor's forces
        spread over its stance", with ``soft_end_weight`` decided beside it): the
        Rajagopal run in shoes (``benchmarks/grf_opensim.py --trial run --shoes``,
        seeds 0-2) vertical GRF 123.9 -> 73.2 % body weight (correlation 0.42-0.48
        -> 0.69-0.73); table 1, true key poses, seeds 0-2, CMU / jump / run 2.07 /
        2.20 / 4.22 -> 2.10 / 1.99 / 4.01 cm.  A walker loses with it (the OpenSim
        walk 7.2 -> 8.7 %, table 1's walk 2.95 -> 3.27 cm): there the force rate
        shapes the forces.
    start : {"auto", "propagated", "linear"}
        Starting motion of the segment programs (``init.solve_with_start``):
        ``auto`` solves from the linear interpolation of the key poses and again,
        from frame-by-frame fits propagated from the keyframes, the segments that
        then reproject far above the noise or do not converge (measured: the run
        14.6 -> 8.1 cm, the others unchanged); ``propagated`` always from those
        fits; ``linear`` never.
    relaxed_accel_factor : float
        The relaxed pass (``relax.py``, after the firm one from a cold start)
        multiplies ``accel_weight`` by this (0 < factor <= 1), and every later
        solve of that segment from its solution uses the weight it was solved
        with (``diagnostics.segments[*].accel_weight``); the loosening then
        leaves it alone where it is as light already.  1 (the default): the
        relaxed pass frees the swing only.  Measured with 0.2 on the actors
        that fly (``benchmarks/interpolation.py --quick --no-speed --seeds 0 1
        2``, true key poses, the factor then set for them in ``for_flights``;
        ``--set relaxed_accel_factor=0.2 --motions cmu,jump,run`` gives the same
        at seed 0; docs/design/interpolation.md, "A lighter acceleration weight
        in the relaxed pass"): CMU 2.43 -> 2.15 cm, jump 2.25 -> 2.10,
        run 5.29 -> 5.28, but the speed benchmark's 20-frame segment 0.63-0.65 ->
        0.90-1.01 s (3 -> 10 relaxed iterations), and with the keyframe stage's key
        poses (refitted) nothing gained; on the grounded walk (weight 100) it
        moved the seeds both ways (2.86 -> 3.03 cm).
    force_rate_weight : float or None
        Weight (s) on the integral over time of the squared rate of change of
        the total contact force (units of ``m g`` per s; the sum over frames
        of ``|F(t+1) - F(t)|^2 / dt``): damps the one- or two-frame spikes of
        several body weights at heel strikes and lifts.  Never across a
        flight's ends nor for ``oracle.LANDING_IMPACT_S`` after a landing.
        None (the default): ``GROUNDED_FORCE_RATE`` for an actor whose
        contacts leave no frame in the air (a walk: the ground's push changes
        smoothly), 0 for one that flies (jumps and runs: with the rate their
        joint error rose, table 1 with true key poses in session 5 CMU 2.92 ->
        3.15 cm at 15, and at 3 the CMU clip did not converge);
        :meth:`for_flights` decides (``build_problem``).  Measured in session
        6, with the acceleration weight still 3000, on the OpenSim walk's full
        trial (refitted key poses, which draw the segments' forces together at
        the keyframes, ``refit.consensus_key_forces``):
        vertical GRF error 56.8 % body weight at 0, 10.1 at 3, 7.6 at 6, 7.0 at
        10 and 15; over noise seeds 0-3 at 60 fps 7.6-8.7 % at 6, 5.4-7.0 at 10;
        at 30 fps (seeds 0-2) 7.5-9.9 at 6, 7.1-7.5 at 10.  Table 1's DeepMimic
        walk 4.72 / 5.39 / 5.58 / 5.74 / 5.87 cm at 0 / 3 / 6 / 10 / 15 (that
        recording loops with a one-frame step of 1.07 body weights, which the
        rate smooths away).
    foot_force_rate_share : float
        Each foot's own force rate, as a share of ``force_rate_weight`` (the
        same integral of each foot's summed contact force, beside the total's):
        with the total alone the load can jump from one foot to the other in
        double support, and from heel to ball, at no cost.  On the OpenSim walk
        (seed 0, `benchmarks/grf_opensim.py`) 0.1 took the per-foot vertical
        GRF error from 16.8 to 10.8 % body weight and the total's from 6.9 to
        7.2 (docs/design/interpolation.md, "Session 25: each foot's own force
        rate").  0: the total only.
    contact_soft_ends_s : float
        How long (s, at least one frame) the first and last frames of a ground
        contact that hands the weight over (another contact holds on the far
        side: a heel strike, a heel or toe lifting) are soft: the point keeps
        its place on the floor plane but may be above the floor, and there it
        may not push (the objective pays ``soft_end_weight`` x sole gap x
        vertical force).  Marked contacts begin and end a frame or two off (the
        benchmarks' detected ones too: a heel 11-19 mm above the floor in the
        first frame of its contact on the OpenSim walk), and a point held on
        the floor there pulls the body down.  Take-offs and landings stay held.
        Default 0.03 s (one frame at 30 fps, two at 60); 0 holds every contact
        frame.  None, the default before, means the default.  Never in refit's
        first pass (``refit.first_pass_settings``).  Measured
        (docs/design/interpolation.md, "Soft contact ends"): table 1 with true
        key poses CMU 3.25 -> 3.14, walk 5.49 -> 4.72 cm, the keyframe stage's
        key poses as good or better on all nine motion-seeds, the OpenSim walk's
        vertical GRF error 64.4 -> 47.5 % body weight (with the force rate 15:
        7.5 -> 3.7 %); a drag re-solve takes one IPOPT iteration more, paid for
        by threaded frame Jacobians (``framemodel.mapped``).
    soft_end_weight : float or None
        What a soft contact end pays per metre of sole gap per ``m g`` of the
        point's vertical force (``contact_soft_ends_s``).  None (the default):
        ``FLIGHT_SOFT_END_WEIGHT`` (3e4) for an actor that flies,
        ``GROUNDED_SOFT_END_WEIGHT`` (1e3) for one that never does
        (:meth:`for_flights`): it must outweigh what the flier's heavier
        ``force_weight`` saves by splitting the load onto a point that lifts
        (at 1e3 a heel 1.3 cm up pushed 6 % of the body weight).
    contact_roll_off_s : float
        How long (s) before its last frame a ground phase that ends on a held key
        pose holding its point more than ``ROLL_LIFT_M`` above its rest is soft
        (``GroundPhase.rolls_off``): a contact labelled up to a keyframe where the
        foot has already lifted.  A heel there rolls about its ball (its x and y
        free), the ball beside it is held in all three coordinates, and a heel
        phase with no other key pose takes its place from its ball's and the flat
        foot.  0 turns it off.  Measured (docs/design/interpolation.md, "A rolling
        heel before a lifted key pose"): table 1's walk 3.23 -> 2.97 cm, slide
        0.76 -> 0.81-0.87 mm; CMU, jump and run unchanged.  ``reconstruct
        --soft-ends 0`` sets it to 0 too.
    toe_roll_s : float
        How long (s, at most half the phase, at least one frame held) before its
        last frame a ball of foot contact that ends in a take-off (no contact on
        the far side: a runner's or a jumper's push-off) may roll up about its toe
        tip (:func:`toe_roll_frames`): the tip keeps the ball's place on the floor
        (``framemodel.tip_position``, ``TOE_TIP_FRACTION`` of the metatarsal ahead,
        ``SHOE_TIP_FRACTION`` in shoes: :func:`tip_fraction`, and the sole height
        down when the ball rests), the ball rises above its
        sole and pushes no more (the tip does).  Held on the floor to the last
        frame instead, the ball pulls the body down, and the flight's start is a
        one-frame push of several body weights.  Measured (docs/design/
        interpolation.md, "Session 27: a take-off rolls onto the toes"): table 1
        with true key poses, seeds 0-2, CMU 2.43 -> 2.11 cm, jump 2.25 -> 2.14, run
        5.29 -> 5.05, the flights' ``|a - g|`` 1.69-1.71 -> 0.88-0.91 (CMU) and 1.68
        -> 0.92-0.94 m/s^2 (jump); the walk (no take-off) unchanged.  0 holds the ball to the
        end, as before.  ``reconstruct --soft-ends 0`` sets it to 0 too.
    prior_weight : float
        Weak weight on the squared distance (rad, m) of every dof from the
        linear interpolation of the key poses: settles the dofs the images
        and physics leave free (the twist of a straight limb, the neck's
        twist), far below the image term's curvature.
    out_of_plane_prior_weight : float
        The same pull, in place of ``prior_weight``, on the dofs that take a
        limb or the spine out of its swing plane (``OUT_OF_PLANE_DOFS``: every
        abduction, twist, side bend and toe-out).  The images barely see them
        (a limb turned out of its plane moves along the viewing rays) and
        physics hardly does, so a prior as weak as the rest's let a walker's
        swinging leg and arms leave their planes (docs/design/interpolation.md,
        "The out-of-plane pull").  Measured at 100 against 10
        (``benchmarks/interpolation.py --quick --no-speed``): table 1 with true
        key poses CMU / jump / run / walk 2.92 / 2.99 / 5.90 / 4.66 -> 2.98 /
        2.94 / 5.74 / 3.73 cm, with the keyframe stage's 5.62 / 7.79 / 16.57 /
        7.22 -> 5.04 / 7.64 / 16.14 / 6.63; the OpenSim walk's vertical GRF
        7.4 -> 6.9 % body weight.
    clavicle_prior_weight : float
        The same pull, in place of ``prior_weight``, on the clavicles'
        elevation and protraction (``CLAVICLE_DOFS``).  No tracked point sits on
        the shoulder, so at the weak pull a clavicle took the place of a
        humerus the swing pull held back: table 1's runner (DeepMimic, two key
        poses 23 frames apart) shrugged 0.78 rad where the recording's arm
        swings back 1 rad from the shoulder (docs/design/interpolation.md,
        "Session 28: the clavicles' own pull").  Heavier than the rest,
        lighter than the out-of-plane pull, which left the jumper's raised arm
        no way to reach its tracked wrist.  Measured
        (``benchmarks/interpolation.py --quick --no-speed --seeds 0 1 2``, mean
        of the seeds, true key poses): at 30 against 10, CMU / jump / run /
        walk 2.11 / 2.14 / 5.05 / 2.93 -> 2.07 / 2.20 / 4.22 / 2.95 cm.
    swing_prior_weight : float or None
        The same pull on the limbs' flexion (``SWING_BONES``: shoulders,
        elbows, hips, knees), applied in a second pass: a segment solved from a
        cold start is solved with ``prior_weight`` on them, then again from that
        solution with this weight (``relax.py``; a relaxed pass that does not
        converge keeps the first); a solve from a previous solution uses this
        weight at once.  Over a segment a gait cycle long the key poses' interpolation
        says the limbs do not swing, and the firm pull held the arms and the
        swinging leg back where the images see the swing along the viewing
        rays; from the linear start the light pull alone let a recording the
        physics cannot follow fall into another basin.  None: one pass, the
        swing at ``prior_weight``.  Measured (docs/design/interpolation.md,
        "The swing pull, relaxed"; ``benchmarks/interpolation.py --quick
        --no-speed --seeds 0 1 2``): table 1 with true key poses, mean over the
        seeds, CMU / jump / run / walk 3.03 / 3.10 / 5.78 / 3.80 -> 2.99 /
        2.28 / 5.28 / 3.23 cm; with the keyframe stage's (seed 0) 5.04 / 7.64 /
        16.14 / 6.63 -> 4.89 / 6.85 / 16.10 / 6.37.
    key_poses : {"auto", "hard", "refit", "soft"}
        ``hard``: each segment between keyframes is its own program, its end
        poses held exactly.  ``refit``: the same segments, first solved with
        their key poses (ends included) as priors of the widths below, each
        key pose then the mean of what its segments made of it, the
        segments solved again holding those (``refit.py``; on the OpenSim
        walk with the keyframe stage's key poses: vertical GRF error 140 ->
        64 % body weight, 7.5 % with ``force_rate_weight = 15``, 3D error
        9.0 -> 7.1 cm; about 1.5x the time of ``hard``: 2.9 against 1.9 s
        on 100 frames).  ``soft``: the whole clip one program, every key
        pose a set of unknowns shared by the frames on both sides, pulled towards the given pose with the
        widths below, the velocity continuous across keyframes (7.0 % with
        the force rate, one sequential program: several times slower than
        ``refit``).  A soft program that fails is solved again hard, with a
        warning; the result is a success only when that converges.
        ``auto`` (default): ``refit`` when the keyframe result says how
        uncertain its key poses are (``key_pose_sigma``, written by the
        keyframe stage for points placed by hand), with those widths;
        ``hard`` when it does not (exact key poses: with the recordings'
        true key poses held is best, ``benchmarks/interpolation.py``).
    key_depth_sigma_m : float
        Width (m) of a key pose's root-translation prior along the camera ray
        through the root: what a monocular keyframe stage knows worst.
    key_lateral_px : float
        Width of the root-translation prior across the ray, in pixels at the
        root's depth (``depth * key_lateral_px / focal`` metres).
    key_angle_sigma_rad : float
        Width (rad) of the prior on the key poses' root rotation and joint
        angles.
    join_flights : bool
        Solve the segments on both sides of a keyframe in flight as one
        program, the key pose held (one ballistic arc, velocity continuous);
        a joined segment that fails is solved in pieces.  Off by default:
        measured on CMU 01_01, the joined 60-frame segment did not converge
        in 150 iterations where the pieces took 15 and 14.
    contact_breaks : bool
        Double knots between frames whose contacts differ (the acceleration
        may jump there).  Off: dynamics hold only at frames, so the extra
        piece between two frames could carry an unphysical impulse (measured:
        a 20 cm jump of the centre of mass at a take-off); with a knot at
        every frame the accelerations at the frames are free anyway.
    fine_frames_per_control, coarse_frames_per_control : float
        Spline resolution of the root and leg dofs (which contacts constrain)
        and of the upper body.
    hessian : {"gauss-newton", "limited-memory"}
        Hessian of the program's Lagrangian given to IPOPT.
    max_iter : int
        IPOPT iteration limit per segment.
    tol : float
        IPOPT convergence tolerance.
    objective_tol : float
        The solve also ends when the objective changes by less than this
        fraction for three iterations with the constraints met (the
        Gauss-Newton Hessian reaches the optimum long before IPOPT's dual
        infeasibility certifies it).
    constraint_tol : float
        Largest accepted violation of the root rows, as a fraction of the
        body weight ``m g`` (1e-3: 0.7 N for 70 kg; the target is 0.5 %), and
        a tenth of it in metres for the contacts (0.1 mm).
    workers : int or None
        Processes for the segments; None: one per segment when there are at
        most two per core, else one per core (``solve.default_workers``).
    continuity : {"auto", "velocity", "position"}
        ``auto`` (default): segments meet at the key poses, and are solved again
        with the velocity continuous at the keyframes (``solve.velocity_pass``)
        where their contact forces do not carry the body's weight
        (``weight_balance.py``: a run with keyframes mid-stance); ``velocity``:
        the velocity continuous at every keyframe, after every path (slower);
        ``position``: segments meet at the key poses only (the paper's).
    max_sole_gap_m : float
        A key pose may put a contact sole this far from the floor; farther is
        ``contact_off_floor``.
    max_contact_shift_m : float
        Key poses may disagree this much on a stationary contact's location;
        refitted or solved ones (``key_poses`` "refit" / "soft") by
        ``key_depth_sigma_m`` more.
    max_flight_s : float
        Longest time without any contact (a 1 s flight needs the centre of
        mass to rise 1.2 m).
    max_contact_height_m : float
        After the solve: the images may put a contact point this far above
        its place on the floor; farther is ``contact_off_floor``.
    loosen_px_factor : float
        A converged segment reprojecting more than this many times ``noise_px``
        from its observations is over-smoothed: it is solved again, warm, with
        the acceleration weight divided by 5, and kept if it comes at least 10 %
        closer (``discrepancy.loosen_over_smoothed``; the segment's
        ``diagnostics.segments[*].accel_weight`` then says the weight).  0 turns
        it off.
    max_reprojection_px : float
        After the solve: the mean reprojection error of a segment above
        which the fit is ``poor_fit``.
    """

    mu: float = 0.8
    source_weights: dict = field(default_factory=lambda: {"key": 1.0, "track": 1.0, "drag": 10.0})
    robust: str = "cauchy"
    robust_scale_px: float = 8.0
    noise_px: float = 2.0
    image_weight: float = 1.0
    torque_weight: float = 30.0
    accel_weight: float = None
    force_weight: float = None
    prior_weight: float = 10.0
    out_of_plane_prior_weight: float = 100.0
    clavicle_prior_weight: float = 30.0
    swing_prior_weight: float = 2.0
    relaxed_accel_factor: float = 1.0
    force_rate_weight: float = None
    foot_force_rate_share: float = FOOT_FORCE_RATE_SHARE
    contact_soft_ends_s: float = SOFT_ENDS_S
    soft_end_weight: float = None
    shoulder_torque_factor: float = None
    contact_roll_off_s: float = ROLL_S
    toe_roll_s: float = TOE_ROLL_S
    start: str = "auto"
    contact_breaks: bool = False
    key_poses: str = "auto"
    key_depth_sigma_m: float = 0.03
    key_lateral_px: float = 1.0
    key_angle_sigma_rad: float = 0.03
    join_flights: bool = False
    fine_frames_per_control: float = 1.0
    coarse_frames_per_control: float = 2.0
    hessian: str = "gauss-newton"
    max_iter: int = 150
    tol: float = 1e-6
    objective_tol: float = 1e-4
    constraint_tol: float = 1e-3
    workers: object = None
    continuity: str = "auto"
    max_sole_gap_m: float = 0.05
    max_contact_shift_m: float = 0.05
    max_flight_s: float = 1.0
    max_contact_height_m: float = 0.06
    loosen_px_factor: float = 1.5
    max_reprojection_px: float = 15.0

    def soft_ends_s(self):
        """``contact_soft_ends_s`` as a float (None, accepted from older callers: the default)."""
        if self.contact_soft_ends_s is None:
            return SOFT_ENDS_S
        return float(self.contact_soft_ends_s)

    def for_key_poses(self, key_pose_sigma):
        """These settings for key poses of uncertainty ``key_pose_sigma``.

        Parameters
        ----------
        key_pose_sigma : dict or None
            The keyframe result's ``key_pose_sigma`` (``{"depth_m", "lateral_px",
            "angle_rad"}``, all > 0) or None (exact key poses).

        Returns
        -------
        Settings
            ``auto`` decided (``refit`` with uncertain key poses, else
            ``hard``); the prior widths ``key_*`` those of ``key_pose_sigma``
            when given (the keyframe stage knows its key poses best), else
            unchanged.
        """
        out = self
        if key_pose_sigma is not None:
            out = replace(out, key_depth_sigma_m=key_pose_sigma["depth_m"],
                          key_lateral_px=key_pose_sigma["lateral_px"],
                          key_angle_sigma_rad=key_pose_sigma["angle_rad"])
        if out.key_poses == "auto":
            out = replace(out, key_poses="hard" if key_pose_sigma is None else "refit")
        return out

    def for_flights(self, flights, arm_supports=False):
        """These settings with the defaults that depend on an actor's flights decided.

        Parameters
        ----------
        flights : list of (int, int)
            The actor's airborne frame ranges (``_flights``).
        arm_supports : bool
            Whether a fixed contact holds a point of an arm (``ARM_POINTS``): the
            shoulders' torque factor is then 1, as for an actor that flies.

        Returns
        -------
        Settings
            ``force_rate_weight``, ``accel_weight``, ``force_weight``,
            ``soft_end_weight`` and ``shoulder_torque_factor`` floats: as given,
            else ``GROUNDED_FORCE_RATE``, ``GROUNDED_ACCEL_WEIGHT``,
            ``GROUNDED_FORCE_WEIGHT``, ``GROUNDED_SOFT_END_WEIGHT`` and
            ``GROUNDED_SHOULDER_TORQUE_FACTOR`` when ``flights`` is empty, 0,
            ``ACCEL_WEIGHT``, ``FLIGHT_FORCE_WEIGHT``, ``FLIGHT_SOFT_END_WEIGHT`` and 1
            when it is not (``ACCEL_WEIGHT`` too for an actor that never flies but
            whose force rate is 0; the shoulders' 1 too with ``arm_supports``).
        """
        rate, accel, force = self.force_rate_weight, self.accel_weight, self.force_weight
        gap, shoulder = self.soft_end_weight, self.shoulder_torque_factor
        if rate is None:
            rate = 0.0 if flights else GROUNDED_FORCE_RATE
        if accel is None:
            # lighter only where the force rate smooths the centre of mass instead
            accel = GROUNDED_ACCEL_WEIGHT if not flights and rate > 0 else ACCEL_WEIGHT
        if force is None:
            force = FLIGHT_FORCE_WEIGHT if flights else GROUNDED_FORCE_WEIGHT
        if gap is None:
            gap = FLIGHT_SOFT_END_WEIGHT if flights else GROUNDED_SOFT_END_WEIGHT
        if shoulder is None:
            shoulder = 1.0 if flights or arm_supports else GROUNDED_SHOULDER_TORQUE_FACTOR
        return replace(self, force_rate_weight=float(rate), accel_weight=float(accel),
                       force_weight=float(force), soft_end_weight=float(gap),
                       shoulder_torque_factor=float(shoulder))

    def validate(self):
        """Raise ValueError naming the first bad setting."""
        checks = [("mu", self.mu > 0), ("robust_scale_px", self.robust_scale_px > 0),
                  ("noise_px", self.noise_px > 0), ("image_weight", self.image_weight >= 0),
                  ("torque_weight", self.torque_weight >= 0),
                  ("accel_weight", _finite_nonneg(self.accel_weight, none_ok=True)),
                  ("force_weight", _finite_nonneg(self.force_weight, none_ok=True)),
                  ("shoulder_torque_factor", _finite_nonneg(self.shoulder_torque_factor, none_ok=True)),
                  ("soft_end_weight", _finite_nonneg(self.soft_end_weight, none_ok=True)),
                  ("prior_weight", self.prior_weight >= 0),
                  ("out_of_plane_prior_weight", self.out_of_plane_prior_weight >= 0),
                  ("clavicle_prior_weight", _finite_nonneg(self.clavicle_prior_weight)),
                  ("relaxed_accel_factor", isinstance(self.relaxed_accel_factor, (int, float))
                   and 0 < float(self.relaxed_accel_factor) <= 1),
                  ("swing_prior_weight", _finite_nonneg(self.swing_prior_weight, none_ok=True)),
                  ("foot_force_rate_share", _finite_nonneg(self.foot_force_rate_share)),
                  ("force_rate_weight", _finite_nonneg(self.force_rate_weight, none_ok=True)),
                  ("loosen_px_factor", self.loosen_px_factor >= 0),
                  ("contact_soft_ends_s", _finite_nonneg(self.contact_soft_ends_s, none_ok=True)),
                  ("contact_roll_off_s", _finite_nonneg(self.contact_roll_off_s)),
                  ("toe_roll_s", _finite_nonneg(self.toe_roll_s)),
                  ("fine_frames_per_control", self.fine_frames_per_control > 0),
                  ("coarse_frames_per_control", self.coarse_frames_per_control > 0),
                  ("max_iter", self.max_iter >= 1), ("tol", self.tol > 0),
                  ("max_flight_s", self.max_flight_s > 0),
                  ("key_depth_sigma_m", self.key_depth_sigma_m > 0),
                  ("key_lateral_px", self.key_lateral_px > 0),
                  ("key_angle_sigma_rad", self.key_angle_sigma_rad > 0)]
        for name, ok in checks:
            if not ok:
                raise ValueError(f"settings.{name}: invalid value {getattr(self, name)!r}")
        if self.robust not in ("cauchy", "geman_mcclure", "l2"):
            raise ValueError(f"settings.robust: expected cauchy, geman_mcclure or l2, got {self.robust!r}")
        if self.continuity not in ("auto", "velocity", "position"):
            raise ValueError(f"settings.continuity: expected auto, velocity or position, got {self.continuity!r}")
        if self.start not in ("auto", "propagated", "linear"):
            raise ValueError(f"settings.start: expected auto, propagated or linear, got {self.start!r}")
        if self.key_poses not in KEY_POSE_MODES:
            raise ValueError(f"settings.key_poses: expected one of {', '.join(KEY_POSE_MODES)}, "
                             f"got {self.key_poses!r}")
        if self.hessian not in ("gauss-newton", "limited-memory"):
            raise ValueError(f"settings.hessian: expected gauss-newton or limited-memory, got {self.hessian!r}")
        unknown = set(self.source_weights) - set(SOURCES)
        if unknown:
            raise ValueError(f"settings.source_weights: unknown sources {sorted(unknown)}")
        return self


class ProblemError(SolveError):
    """The capture asks for something the interpolation cannot honour.

    Attributes
    ----------
    status : str
        Machine-readable status (``contact_off_floor``, ``contact_moves``,
        ``flight_too_long``, ...).
    """

    def __init__(self, status, message):
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class GroundPhase:
    """A foot point resting on the ground over frames ``start..end`` (inclusive).

    ``target`` is the point's world position while in contact (z = the height it
    rests at: held key poses inside the phase, else ``ActorProblem.sole_height``), or
    None when no keyframe fixes it (the segment estimates it).  ``rolls_off``: the
    phase ends on a held key pose that holds its point more than :data:`ROLL_LIFT_M`
    above its rest, so the foot was already lifting before that keyframe (its last
    ``Settings.contact_roll_off_s`` are soft: ``oracle.Oracle``).
    """

    point: str
    start: int
    end: int
    target: object = None
    rolls_off: bool = False


@dataclass(frozen=True)
class FixedPhase:
    """A point stationary at ``target`` (or at an unknown place when None)."""

    point: str
    start: int
    end: int
    target: object = None


@dataclass(frozen=True)
class DistancePhase:
    """Two points at constant distance ``length`` (unknown when None)."""

    points: tuple
    start: int
    end: int
    length: object = None


@dataclass
class Segment:
    """One segment between consecutive keyframes, with local arrays.

    Attributes
    ----------
    index : int
    frames : ndarray (n,)
        Frame numbers, both keyframes included.
    q_start, q_end : ndarray (37,)
    cam_R (n, 3, 3), cam_t (n, 3), cam_f (n,), cam_c (n, 2)
    uv : ndarray (n, 3, 18, 2)
        Observations per source slot (``SOURCES``), NaN where none.
    w : ndarray (n, 3, 18)
        Their weights (0 where none).
    ground, fixed, distance : lists of phases clipped to the segment.
    interior_keys : list of (int, ndarray (37,))
        Keyframes inside the segment: frame offset and key pose, held by
        equality constraints (``hard``) or priors (``soft``).
    soft_keys : bool
        The key poses (ends included) are priors, not constraints
        (``Settings.key_poses == "soft"``): the spline's end controls are
        unknowns too.
    key_prior : list of (int, ndarray (37,), ndarray (37, 37))
        With ``soft_keys``: per keyframe (ends included) its frame offset, its
        pose and the prior's information matrix (inverse covariance, rad^-2 /
        m^-2; the root translation's 3x3 block from the camera ray).
    end_forces : (ndarray (3,) or None, ndarray (3,) or None)
        Total contact force (units of ``m g``) that the first and last frames'
        force is drawn to by the force-rate term, as if it were the force of
        the neighbouring segment's frame at that keyframe
        (``ActorProblem.key_forces``); None leaves an end free.
    """

    index: int
    frames: np.ndarray
    q_start: np.ndarray
    q_end: np.ndarray
    cam_R: np.ndarray
    cam_t: np.ndarray
    cam_f: np.ndarray
    cam_c: np.ndarray
    uv: np.ndarray
    w: np.ndarray
    ground: list
    fixed: list
    distance: list
    interior_keys: list = field(default_factory=list)
    soft_keys: bool = False
    key_prior: list = field(default_factory=list)
    end_forces: tuple = (None, None)

    @property
    def n(self):
        return len(self.frames)

    def key_interpolation(self):
        """Poses (n, 37) linear between the segment's key poses (ends and interior)."""
        t = [0] + [k for k, _ in self.interior_keys] + [self.n - 1]
        q = np.array([self.q_start] + [v for _, v in self.interior_keys] + [self.q_end])
        s = np.arange(self.n)
        return np.stack([np.interp(s, t, q[:, d]) for d in range(q.shape[1])], axis=1)


@dataclass
class ActorProblem:
    """Everything known about one actor over frames ``frames[0]..frames[-1]``.

    Attributes
    ----------
    name : str
    frames : ndarray of int (F,)
    fps : float
    mass_kg : float
    lengths : ndarray (17,)
        Bone lengths (m), ``names.BONES`` order.
    params : ndarray (160,)
        Inertial parameters (``solvers.dynamics.body_parameters``).
    sole : dict
        ``{"ankle": m, "toe": m}`` heel and ball sole heights, as stated (the keyframe
        result's); :meth:`sole_height` gives where each point rests.
    key_frames : ndarray of int (K,)
    key_q : ndarray (K, 37)
    cam_R, cam_t, cam_f, cam_c : per-frame camera (F, ...)
    uv, w : per-frame observations (F, 3, 18, 2) and weights (F, 3, 18)
    ground, fixed, distance : lists of phases (frame numbers)
    flights : list of (int, int)
        Runs of frames with no contact.
    settings : Settings
        Decided for this actor (``Settings.for_key_poses``, ``Settings.for_flights``):
        ``key_poses`` is not ``auto``; ``force_rate_weight``, ``accel_weight``,
        ``force_weight``, ``soft_end_weight`` and ``shoulder_torque_factor`` are
        floats.
    warnings : list of str
    """

    name: str
    frames: np.ndarray
    fps: float
    mass_kg: float
    lengths: np.ndarray
    params: np.ndarray
    sole: dict
    key_frames: np.ndarray
    key_q: np.ndarray
    cam_R: np.ndarray
    cam_t: np.ndarray
    cam_f: np.ndarray
    cam_c: np.ndarray
    uv: np.ndarray
    w: np.ndarray
    ground: list
    fixed: list
    distance: list
    flights: list
    settings: Settings
    warnings: list = field(default_factory=list)
    # refit's first pass (``refit.solve_refit``): the segments between keyframes as
    # with hard key poses, each with its key poses (ends included) as priors
    soft_segments: bool = False
    # keyframe number -> total contact force there (3,), units of m g, that a segment
    # ending at that keyframe is drawn to by the force-rate term as by a neighbouring frame
    # (refit's held pass: the first pass's consensus; Segment.end_forces)
    key_forces: dict = field(default_factory=dict)
    # foot point -> the height (m) it rests at in ground contact (_rest_heights); a point
    # not in it rests at its stated sole height
    rest_heights: dict = field(default_factory=dict)
    # the toe tip's reach ahead of the ball, a fraction of the metatarsal (tip_fraction)
    tip_fraction: float = framemodel.TOE_TIP_FRACTION

    @property
    def dt(self):
        return 1.0 / self.fps

    def touching(self):
        """Per frame: whether any contact is active, bool (F,)."""
        return touching_frames(self.frames, self.ground, self.fixed)

    def frame_soles(self):
        """The frame Functions' ``sole``: the heel's and the ball's stated sole heights (m),
        the height the balls rest at (``sole_height``, the mean of the two; m), above which
        a ball has rolled about its toe tip (``framemodel.tip_position``), and the tip's
        reach (``tip_fraction``)."""
        return [self.sole["ankle"], self.sole["toe"], self.toe_rest(), self.tip_fraction]

    def toe_rest(self):
        """Height (m) the balls rest at: the mean of their ``sole_height``."""
        return 0.5 * (self.sole_height("toe.L") + self.sole_height("toe.R"))

    def toe_roll(self):
        """``toe_roll_frames`` of the clip: ball -> the frames it rolls about its toe tip."""
        return toe_roll_frames(self.frames, self.ground, self.fixed, self.dt, self.settings.toe_roll_s)

    @property
    def n_frames(self):
        return len(self.frames)

    def index(self, frame):
        return int(frame) - int(self.frames[0])

    def sole_height(self, point):
        """Height (m) of a foot contact point above the floor when it rests on it: where
        held key poses put it (``rest_heights``), else its stated sole height."""
        h = self.rest_heights.get(point)
        return float(h) if h is not None else self.sole["ankle" if point.startswith("ankle") else "toe"]

    def split_keys(self):
        """Indices into ``key_frames`` where segments meet.

        Every keyframe except those in flight (no contact at that frame): a
        flight is one ballistic arc, so the segments on both sides of a
        keyframe inside it are solved as one, the key pose held by equality
        constraints.
        """
        last = len(self.key_frames) - 1
        if self.settings.key_poses == "soft":
            return [0, last]
        airborne = set()
        if self.settings.join_flights:
            for a, b in self.flights:
                airborne.update(range(a, b + 1))
        return [i for i, k in enumerate(self.key_frames) if i in (0, last) or int(k) not in airborne]

    @property
    def n_segments(self):
        return len(self.split_keys()) - 1

    def segment_frames(self, i):
        """First and last frame of segment ``i``."""
        sk = self.split_keys()
        return int(self.key_frames[sk[i]]), int(self.key_frames[sk[i + 1]])

    def segments(self):
        """The segments, in order."""
        return [self.segment(i) for i in range(self.n_segments)]

    def segment(self, i):
        sk = self.split_keys()
        return self.segment_between(sk[i], sk[i + 1], i)

    def segment_between(self, ka, kb, index=0):
        """The segment from keyframe ``key_frames[ka]`` to ``key_frames[kb]`` (indices)."""
        a, b = int(self.key_frames[ka]), int(self.key_frames[kb])
        ia, ib = self.index(a), self.index(b) + 1
        interior = [(int(self.key_frames[k]) - a, self.key_q[k].copy()) for k in range(ka + 1, kb)]

        def clip(phases):
            return clip_phases(phases, a, b)

        soft = self.settings.key_poses == "soft" or self.soft_segments
        prior = [(int(self.key_frames[k]) - a, self.key_q[k].copy(), self.key_information(k))
                 for k in range(ka, kb + 1)] if soft else []
        return Segment(index, self.frames[ia:ib].copy(), self.key_q[ka].copy(), self.key_q[kb].copy(),
                       self.cam_R[ia:ib], self.cam_t[ia:ib], self.cam_f[ia:ib], self.cam_c[ia:ib],
                       self.uv[ia:ib], self.w[ia:ib], clip(self.ground), clip(self.fixed),
                       clip(self.distance), interior, soft, prior,
                       (self.key_forces.get(a), self.key_forces.get(b)))

    def key_information(self, k):
        """Information matrix (37, 37) of the prior on key pose ``k`` (an index of ``key_frames``).

        Root translation: a width of ``key_depth_sigma_m`` along the camera ray
        through the key pose's root and of ``key_lateral_px`` (converted to
        metres at the root's depth) across it; every angle
        ``key_angle_sigma_rad``, independent.
        """
        s = self.settings
        i = self.index(self.key_frames[k])
        R, t, f = self.cam_R[i], self.cam_t[i], float(self.cam_f[i])
        root = self.key_q[k, :3]
        centre = -R.T @ t                                   # x_cam = R X + t
        ray = root - centre
        depth = float(np.linalg.norm(ray))
        d = ray / max(depth, 1e-9)
        lateral = max(depth, 1e-3) * s.key_lateral_px / f
        W = np.diag(np.full(N_DOFS, 1.0 / s.key_angle_sigma_rad ** 2))
        W[:3, :3] = (np.eye(3) - np.outer(d, d)) / lateral ** 2 + np.outer(d, d) / s.key_depth_sigma_m ** 2
        return W


# ---------------------------------------------------------------------------

def _key_poses(actor, kr, capture_actor):
    if kr.dof_values is None or len(kr.dof_names) == 0:
        raise SolveError(f"actor {actor!r}: the keyframe result has no dofs; run the keyframe stage first")
    missing = [d for d in DOF_NAMES if d not in kr.dof_names]
    if missing:
        raise SolveError(f"actor {actor!r}: the keyframe result lacks dof {missing[0]}; "
                         "it was not made by this version's keyframe stage")
    cols = [kr.dof_names.index(d) for d in DOF_NAMES]
    frames = [int(f) for f in kr.frames]
    keys = list(capture_actor.keyframes)
    absent = [k for k in keys if k not in frames]
    if absent:
        raise SolveError(f"actor {actor!r}: the keyframe result has no pose at keyframe {absent[0]}; "
                         "re-run the keyframe stage after adding keyframes")
    q = np.array([kr.dof_values[frames.index(k), cols] for k in keys], float)
    if not np.all(np.isfinite(q)):
        raise SolveError(f"actor {actor!r}: the keyframe result has non-finite dof values")
    return np.array(keys, np.int64), q


def key_pose_sigma(kr, actor):
    """The keyframe result actor's ``key_pose_sigma`` checked, or None when absent.

    Raises
    ------
    SolveError
        Present but not three positive widths.
    """
    raw = kr.extra.get("key_pose_sigma") if isinstance(kr.extra, dict) else None
    if raw is None:
        return None
    keys = ("depth_m", "lateral_px", "angle_rad")
    try:
        out = {k: float(raw[k]) for k in keys}
    except (KeyError, TypeError, ValueError):
        raise SolveError(f"actor {actor!r}: the keyframe result's key_pose_sigma must hold numbers "
                         f"{', '.join(keys)}; got {raw!r}") from None
    if not all(np.isfinite(v) and v > 0 for v in out.values()):
        raise SolveError(f"actor {actor!r}: the keyframe result's key_pose_sigma widths must be > 0; "
                         f"got {raw!r} (leave the field out for exact key poses)")
    return out


def _lengths(kr, actor):
    L = np.empty(len(names.BONES))
    for i, b in enumerate(names.BONES):
        v = kr.bone_lengths_m.get(b)
        if v is None or not np.isfinite(v) or v <= 0:
            raise SolveError(f"actor {actor!r}: the keyframe result has no length for bone {b}")
        L[i] = float(v)
    return L


def _sole_heights(kr, lengths, height_m, lift=None):
    raw = kr.extra.get("sole_heights_m") if isinstance(kr.extra, dict) else None
    out = {}
    if isinstance(raw, dict):
        for key in ("ankle", "toe"):
            vals = [v for k, v in raw.items() if k == key or k.startswith(key + ".")]
            vals = [float(v) for v in vals if isinstance(v, (int, float)) and np.isfinite(v) and v >= 0]
            if vals:
                out[key] = float(np.mean(vals))
    if len(out) < 2:
        if height_m is None:
            leg = lengths[names.BONE_INDEX["femur.L"]] + lengths[names.BONE_INDEX["tibia.L"]]
            ref = DEFAULT_BONE_LENGTHS_M["femur.L"] + DEFAULT_BONE_LENGTHS_M["tibia.L"]
            height_m = REFERENCE_HEIGHT_M * leg / ref
        default = default_sole_heights(height_m)
        for k in ("ankle", "toe"):
            out.setdefault(k, default[k] + (lift or {}).get(k, 0.0))
    return out


def _camera_arrays(frames, kr_camera, capture_camera, actor):
    F = len(frames)
    R = np.empty((F, 3, 3))
    t = np.empty((F, 3))
    f = np.empty(F)
    c = np.empty((F, 2))
    for i, fr in enumerate(frames):
        pose = None
        for cam in (kr_camera, capture_camera):
            if cam is None:
                continue
            try:
                pose = cam.pose(fr)
            except KeyError:
                pose = None
            if pose is not None:
                break
        if pose is None:
            raise SolveError(f"actor {actor!r}: no camera pose at frame {fr}; the keyframe result's camera "
                             "must give one (or the capture a pose per frame)")
        focal = kr_camera.focal(fr) if kr_camera is not None else None
        if focal is None:
            focal = capture_camera.focal(fr)
        if focal is None:
            raise SolveError(f"actor {actor!r}: the focal length at frame {fr} is unknown; the keyframe "
                             "stage should have estimated it")
        R[i], t[i] = pose
        f[i] = focal
        c[i] = (kr_camera if kr_camera is not None else capture_camera).principal_px
    return R, t, f, c


def _observations(actor, frames, settings):
    F = len(frames)
    uv = np.full((F, len(SOURCES), len(names.POINTS), 2), np.nan)
    w = np.zeros((F, len(SOURCES), len(names.POINTS)))
    o = actor.observations
    first, last = int(frames[0]), int(frames[-1])
    m = (o.frame >= first) & (o.frame <= last)
    for fr, p, x, s, wt in zip(o.frame[m], o.point[m], o.uv[m], o.source[m], o.weight[m]):
        if not np.all(np.isfinite(x)) or not wt > 0:
            continue
        k = SOURCES.index(str(s))
        i = int(fr) - first
        uv[i, k, p] = x
        w[i, k, p] = float(wt) * float(settings.source_weights.get(str(s), 1.0))
    return uv, w


def _merge_runs(ranges):
    out = []
    for s, e in sorted(ranges):
        if out and s <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], e))
        else:
            out.append((s, e))
    return out


def _keys_in(key_frames, s, e):
    return [i for i, k in enumerate(key_frames) if s <= k <= e]


# warn when held key poses put a foot point's rest this far off its stated sole height (m)
REST_WARN_M = 0.01
# foot point -> the sole (``sole_heights_m`` key) below it
_SOLE_KIND = {p: "ankle" if p.startswith("ankle") else "toe" for p in names.FOOT_CONTACT_POINTS}


def _rest_heights(by_point, sole):
    """Per foot point, the height (m) it rests at in ground contact: where held key poses
    inside its phases put it.

    A point in contact stays put, so a held ("hard") key pose within a phase fixes its
    height there; holding it at the stated sole height instead would make it jump
    between the keyframe and its neighbours (table 1's recordings stand 0.5-3 cm above
    the soles their loaders estimate; docs/design/interpolation.md, "Where held key
    poses put a resting foot").  A point whose phases hold no key pose inside takes the
    mean offset from the stated sole of the points of its kind (heel, ball) that do, else
    of all that do (a stated sole too low is mostly a floor too low), so a foot's heel and
    ball stay consistent; with none, the stated sole height.  Key
    poses on a phase's first or last frame do not count as they are: a foot landing or
    lifting there is not at rest (the DeepMimic walk's right ball is 2.1 cm up in the
    first frame of its phase); but for a point with no key pose inside its phases,
    :func:`_contacts` passes its heights where the foot pivots on it at a phase's end
    (:func:`_pivot_heights`).  Refitted and soft key poses move with the motion, so they
    hold nothing here (:func:`_contacts` passes none): every point then rests at the
    stated sole height.

    Parameters
    ----------
    by_point : dict of str to list of float
        Heights (m) of each foot point at the held key poses inside its phases (or,
        with none inside, where it pivots at their ends).
    sole : dict
        Stated ``{"ankle": m, "toe": m}``.

    Returns
    -------
    dict of str to float
        Every foot point's rest height.
    """
    kind = _SOLE_KIND
    own = {p: float(np.mean(z)) for p, z in by_point.items() if len(z)}
    out = {}
    for p, k in kind.items():
        if p in own:
            out[p] = own[p]
            continue
        offsets = ([own[q] - sole[kind[q]] for q in own if kind[q] == k]
                   or [own[q] - sole[kind[q]] for q in own])
        out[p] = float(sole[k] + (np.mean(offsets) if offsets else 0.0))
    return out


def _pivot_heights(point, ends, key_frames, P_key, sole):
    """Heights (m) of ``point`` at the held key poses on the ``ends`` (first, last frame)
    of one of its ground phases where it is the foot's pivot: no higher above its stated
    sole than the foot's other point, and less than :data:`PIVOT_REST_M` above it.

    A key pose on a phase's end often has the foot landing or lifting (the DeepMimic
    walk's right ball is 2.1 cm up in the first frame of its phase, its left heel 4.3 cm
    in the last of its), so :func:`_rest_heights` does not take its heights as they are;
    but the point the foot turns about there (the heel at a heel strike, the ball at a
    heel-off) is at rest.  Table 1's walk and jump hold no key pose inside their phases,
    and their recordings stand above the stated soles (the walk's heels and balls 0.5-0.75
    cm, the jump's 0.3-2.7 cm; docs/design/interpolation.md, "Where a foot pivots at a
    phase's ends").
    """
    mate = ("toe" if point.startswith("ankle") else "ankle") + point[point.index("."):]
    out = []
    for k in sorted({i for f in ends for i in _keys_in(key_frames, f, f)}):
        up = P_key[k, _P[point], 2] - sole[_SOLE_KIND[point]]
        if up <= P_key[k, _P[mate], 2] - sole[_SOLE_KIND[mate]] and up < PIVOT_REST_M:
            out.append(float(P_key[k, _P[point], 2]))
    return out


def _contacts(actor, frames, key_frames, key_q, lengths, sole, settings, warnings):
    first, last = int(frames[0]), int(frames[-1])
    P_key = forward_kinematics(key_q, lengths)      # (K, 18, 3)
    by_kind = {"ground": {}, "fixed": {}, "distance": {}}
    for c in actor.contacts:
        s, e = max(c.start, first), min(c.end, last)
        if s > e:
            continue
        by_kind[c.kind].setdefault(tuple(c.points), []).append((s, e))
    ground, fixed, distance = [], [], []
    # Estimated key poses are refitted (or solved) with the motion, each within
    # about its depth width of where the keyframe stage put it, so two of them
    # may disagree by that much more on a foot's place and still meet there.
    shift_tol = settings.max_contact_shift_m
    if settings.key_poses in ("refit", "soft"):
        shift_tol += settings.key_depth_sigma_m
    runs = {point: _merge_runs(ranges) for (point,), ranges in by_kind["ground"].items()}
    # the heights of held key poses inside each ground phase (its ends excluded), per phase
    # and per point: where the points rest (_rest_heights)
    inside, by_point, pivots = {}, {}, {}
    if settings.key_poses == "hard":
        for point, phases in runs.items():
            for s, e in phases:
                inside[point, s, e] = P_key[_keys_in(key_frames, s + 1, e - 1), _P[point], 2]
                by_point.setdefault(point, []).extend(inside[point, s, e])
                pivots.setdefault(point, []).extend(_pivot_heights(point, (s, e), key_frames, P_key, sole))
        # a point with no key pose inside its phases rests where it pivots at their ends
        for point, z in pivots.items():
            if not len(by_point.get(point, ())):
                by_point[point] = z
    rest = _rest_heights(by_point, sole)
    off = {p: z - sole[_SOLE_KIND[p]] for p, z in rest.items()}
    far = [p for p in names.FOOT_CONTACT_POINTS if abs(off[p]) > REST_WARN_M]
    if far:
        where = ", ".join(f"{p} {abs(off[p]) * 100:.1f} cm {'above' if off[p] > 0 else 'below'}" for p in far)
        warnings.append(f"the held key poses put the feet off their sole heights ({where}); their ground "
                        "contacts are held there. If the feet stand on the floor, correct the key poses or "
                        "the actor's heel and ball heights")
    for point, phases in runs.items():
        h = sole[_SOLE_KIND[point]]
        for s, e in phases:
            ks = _keys_in(key_frames, s, e)
            target = None
            rolls = (settings.key_poses == "hard" and settings.contact_roll_off_s > 0 and bool(ks)
                     and key_frames[ks[-1]] == e
                     and P_key[ks[-1], _P[point], 2] - rest[point] > ROLL_LIFT_M)
            if ks:
                pts = P_key[ks, _P[point]]
                gap = pts[:, 2] - h
                worst = int(np.argmax(np.abs(gap)))
                if abs(gap[worst]) > settings.max_sole_gap_m:
                    where = "above" if gap[worst] > 0 else "below"
                    raise ProblemError(
                        "contact_off_floor",
                        f"ground contact {point} frames {s}..{e}: the key pose at frame "
                        f"{key_frames[ks[worst]]} puts its sole {abs(gap[worst]) * 100:.1f} cm {where} the floor; "
                        f"check the contact's frames or re-solve that keyframe with the contact")
                # a key pose that rolls the point off does not say where it stood (a heel
                # rolled forward about its ball): the other key poses do, else the place
                # stays that pose's (a ball's), a heel's then from its ball (_rolled_heel_places)
                placed = pts[:-1] if rolls and len(ks) > 1 else pts
                xy = placed[:, :2].mean(axis=0)
                spread = float(np.max(np.linalg.norm(placed[:, :2] - xy, axis=1))) * 2
                if spread > shift_tol:
                    raise ProblemError(
                        "contact_moves",
                        f"ground contact {point} frames {s}..{e}: the key poses at frames "
                        f"{', '.join(str(key_frames[k]) for k in ks)} put it {spread * 100:.1f} cm apart, "
                        "but a foot in contact stays still; shorten the contact or re-solve the keyframes")
                held = inside.get((point, s, e), ())
                target = np.array([xy[0], xy[1], float(np.mean(held)) if len(held) else rest[point]])
            ground.append(GroundPhase(point, s, e, target, rolls))
    if settings.key_poses == "hard":
        ground = _rolled_heel_places(ground, P_key, key_frames, lengths, rest)
    for (point,), ranges in by_kind["fixed"].items():
        for s, e in _merge_runs(ranges):
            ks = _keys_in(key_frames, s, e)
            target = None
            if ks:
                pts = P_key[ks, _P[point]]
                target = pts.mean(axis=0)
                spread = float(np.max(np.linalg.norm(pts - target, axis=1))) * 2
                if spread > shift_tol:
                    raise ProblemError(
                        "contact_moves",
                        f"fixed contact {point} frames {s}..{e}: the key poses put it {spread * 100:.1f} cm "
                        "apart, but a fixed point stays still; shorten the contact or re-solve the keyframes")
            fixed.append(FixedPhase(point, s, e, target))
    for pair, ranges in by_kind["distance"].items():
        for s, e in _merge_runs(ranges):
            ks = _keys_in(key_frames, s, e)
            length = None
            if ks:
                d = np.linalg.norm(P_key[ks, _P[pair[0]]] - P_key[ks, _P[pair[1]]], axis=-1)
                length = float(d.mean())
                if float(d.max() - d.min()) > settings.max_contact_shift_m:
                    warnings.append(f"distance {pair[0]}-{pair[1]} frames {s}..{e}: the key poses disagree "
                                    f"by {float(d.max() - d.min()) * 100:.1f} cm on the distance; "
                                    "their mean is used")
            distance.append(DistancePhase(pair, s, e, length))
    return ground, fixed, distance, rest


def _rolled_heel_places(ground, P_key, key_frames, lengths, rest):
    """``ground`` with the place of each heel phase that rolls off and has no other key
    pose (:func:`_contacts` places the others from their other key poses) from its ball's
    place and the flat foot.

    The key pose on such a phase's last frame has the heel lifted and rolled forward
    about the ball (table 1's walk: 1-2 cm), so it does not say where the heel stood.
    The ball stood where it pivots: the heel's place is the ball phase's, plus the flat
    foot's horizontal heel-ball distance along that key pose's heel-ball direction.
    """
    out = []
    for ph in ground:
        if not (ph.point.startswith("ankle") and ph.rolls_off):
            out.append(ph)
            continue
        side = ph.point[5:]
        ks = _keys_in(key_frames, ph.start, ph.end)
        ball = next((b for b in ground if b.point == "toe" + side and b.target is not None
                     and b.start <= ph.end and b.end >= ph.start), None)
        if len(ks) == 1 and ball is not None:
            heel, toe = P_key[ks[0], _P[ph.point], :2], P_key[ks[0], _P["toe" + side], :2]
            d = (heel - toe) / max(float(np.linalg.norm(heel - toe)), 1e-9)
            foot = float(lengths[names.BONE_INDEX["metatarsal" + side]])
            flat = np.sqrt(max(foot ** 2 - (rest[ph.point] - rest["toe" + side]) ** 2, 0.0))
            xy = np.asarray(ball.target[:2], float) + d * flat
            ph = replace(ph, target=np.array([xy[0], xy[1], ph.target[2]]))
        out.append(ph)
    return out


def tip_fraction(capture_actor):
    """The toe tip's reach ahead of the ball for ``capture_actor`` (a fraction of the
    metatarsal): ``framemodel.SHOE_TIP_FRACTION`` when its capture says it wears footwear,
    else ``framemodel.TOE_TIP_FRACTION``.  Footwear: a ``footwear_lift_m`` above zero (the
    add-on's Shoes, ``reconstruct --shoes``), or a stated ball height (``sole_heights_m``,
    which includes the shoe) more than ``SHOD_BALL_M`` above the bare foot's at the actor's
    height."""
    lift = capture_actor.footwear_lift_m or {}
    if any(float(v) > 0 for v in lift.values()):
        return framemodel.SHOE_TIP_FRACTION
    ball = (capture_actor.sole_heights_m or {}).get("toe")
    bare = default_sole_heights(capture_actor.height_m or REFERENCE_HEIGHT_M)["toe"]
    if ball is not None and float(ball) > bare + SHOD_BALL_M:
        return framemodel.SHOE_TIP_FRACTION
    return framemodel.TOE_TIP_FRACTION


def toe_roll_frames(frames, ground, fixed, dt, roll_s):
    """Clip frames where a ball of foot rolls up about its toe tip before a take-off.

    Parameters
    ----------
    frames : ndarray (F,)
        The clip's frames.
    ground, fixed : sequences of phases
        Ground and fixed contact phases (``.point``, ``.start``, ``.end``).
    dt : float
        Frame interval (s).
    roll_s : float
        ``Settings.toe_roll_s``.

    Returns
    -------
    dict
        ``point -> set of frames``: the last ``roll_s`` (at most half, at least one
        frame of the phase held) of each ball phase that ends before the clip's last
        frame with no contact in the frame after it, and not at a frame where the same
        foot's heel is in contact.
    """
    out = {}
    if roll_s <= 0:
        return out
    touching = touching_frames(frames, ground, fixed)
    first, last = int(frames[0]), int(frames[-1])
    k = max(1, int(np.ceil(roll_s / dt - 1e-9)))
    heel = {}
    for ph in ground:
        if ph.point.startswith("ankle"):
            heel.setdefault(ph.point, set()).update(range(ph.start, ph.end + 1))
    for ph in ground:
        if not ph.point.startswith("toe") or ph.end >= last or touching[ph.end + 1 - first]:
            continue
        m = min(k, (ph.end - ph.start) // 2)
        flat = heel.get("ankle" + ph.point[3:], set())
        out.setdefault(ph.point, set()).update(
            f for f in range(ph.end - m + 1, ph.end + 1) if f not in flat)
    return out


def touching_frames(frames, ground, fixed):
    """Per frame of ``frames`` (F,): whether a ground or fixed contact is active, bool (F,)."""
    first = int(frames[0])
    touching = np.zeros(len(frames), bool)
    for ph in list(ground) + list(fixed):
        touching[ph.start - first:ph.end - first + 1] = True
    return touching


def _flights(frames, ground, fixed, fps, settings):
    first = int(frames[0])
    touching = touching_frames(frames, ground, fixed)
    runs = []
    d = np.diff(np.concatenate([[0], (~touching).astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1):
        runs.append((int(a) + first, int(b) + first))
    for s, e in runs:
        # airborne from the last contact frame before to the first one after
        duration = (e - s + 2) / fps
        if duration > settings.max_flight_s:
            rise = G * duration ** 2 / 8.0
            raise ProblemError(
                "flight_too_long",
                f"frames {s}..{e} have no contact: a flight of {duration:.2f} s would need the centre of "
                f"mass to rise {rise:.1f} m (gravity); mark the ground contacts of these frames "
                "(or fixed contacts for a hand on a support)")
    return runs


def build_problem(capture, keyframe_result, actor_name, settings=None, params=None):
    """Gather and check the interpolation problem of one actor.

    Parameters
    ----------
    capture : Capture
    keyframe_result : Result
        Key poses (dofs), bone lengths, sole heights (``sole_heights_m``) and
        camera from the keyframe stage.
    actor_name : str
    settings : Settings, optional
    params : ndarray (160,), optional
        Inertial parameters; default de Leva from the lengths and mass.

    Returns
    -------
    ActorProblem

    Raises
    ------
    ProblemError
        A hard case the user must fix (its ``status`` names it).
    SolveError
        The keyframe result lacks what is needed.
    """
    from . import dynamics_link

    settings = (settings or Settings()).validate()
    actor = capture.actor(actor_name)
    try:
        kr = keyframe_result.actor(actor_name)
    except KeyError:
        raise SolveError(f"the keyframe result has no actor {actor_name!r}; run the keyframe stage") from None
    key_frames, key_q = _key_poses(actor_name, kr, actor)
    settings = settings.for_key_poses(key_pose_sigma(kr, actor_name))
    lengths = _lengths(kr, actor_name)
    frames = np.arange(int(key_frames[0]), int(key_frames[-1]) + 1, dtype=np.int64)
    if len(frames) < 2:
        raise SolveError(f"actor {actor_name!r}: at least two keyframes are needed")
    fps = float(capture.video.fps)
    sole = _sole_heights(kr, lengths, actor.height_m, actor.footwear_lift_m)
    mass = float(actor.mass_kg)
    if params is None:
        params = dynamics_link.body_parameters(lengths, mass)
    cam_R, cam_t, cam_f, cam_c = _camera_arrays(frames, keyframe_result.camera, capture.camera, actor_name)
    uv, w = _observations(actor, frames, settings)
    warnings = []
    ground, fixed, distance, rest = _contacts(actor, frames, key_frames, key_q, lengths, sole, settings, warnings)
    flights = _flights(frames, ground, fixed, fps, settings)
    settings = settings.for_flights(flights, arm_supports=any(ph.point in ARM_POINTS for ph in fixed))
    return ActorProblem(actor_name, frames, fps, mass, lengths, np.asarray(params, float), sole,
                        key_frames, key_q, cam_R, cam_t, cam_f, cam_c, uv, w, ground, fixed,
                        distance, flights, settings, warnings, rest_heights=rest,
                        tip_fraction=tip_fraction(actor))


def clip_phases(phases, a, b):
    """The phases that overlap frames ``a..b``, cut to them (the same kinds, in order)."""
    out = []
    for ph in phases:
        s, e = max(ph.start, a), min(ph.end, b)
        if s <= e:
            out.append(replace(ph, start=s, end=e))
    return out


def with_key_poses(prob, capture_actor, key_q):
    """``prob`` with other key poses: the contact places they fix are recomputed.

    Parameters
    ----------
    prob : ActorProblem
    capture_actor : formats.Actor
        The capture's actor (its contacts).
    key_q : ndarray (K, 37)
        One pose per ``prob.key_frames``.

    Raises
    ------
    ProblemError
        The new key poses put a ground contact off the floor or move a
        stationary contact (as :func:`build_problem`).
    """
    key_q = np.asarray(key_q, float)
    if key_q.shape != prob.key_q.shape or not np.all(np.isfinite(key_q)):
        raise ValueError(f"key_q: expected finite poses of shape {prob.key_q.shape}, got {key_q.shape}")
    warnings = list(prob.warnings)
    ground, fixed, distance, rest = _contacts(capture_actor, prob.frames, prob.key_frames, key_q, prob.lengths,
                                              prob.sole, prob.settings, warnings)
    return replace(prob, key_q=key_q, ground=ground, fixed=fixed, distance=distance, warnings=warnings,
                   soft_segments=False, rest_heights=rest)


def out_of_plane_dofs():
    """Indices of ``OUT_OF_PLANE_DOFS``' dofs (every abduction, twist, side bend and toe-out)."""
    return np.array([i for i, d in enumerate(DOF_NAMES) if d.split(".")[-1] in OUT_OF_PLANE_DOFS])


def clavicle_dofs():
    """Indices of ``CLAVICLE_DOFS``' dofs (each clavicle's elevation and protraction)."""
    return np.array([i for i, d in enumerate(DOF_NAMES)
                     if d.startswith("clavicle.") and d.split(".")[-1] in CLAVICLE_DOFS])


def swing_dofs():
    """Indices of the flexion dofs of ``SWING_BONES`` (shoulders, elbows, hips, knees)."""
    return np.array([i for i, d in enumerate(DOF_NAMES)
                     if d.split(".")[0] in SWING_BONES and d.endswith(".flex")])


def prior_weights(settings):
    """Weight (37,) of each dof's pull to the key poses' interpolation (``Settings``)."""
    w = np.full(N_DOFS, float(settings.prior_weight))
    w[out_of_plane_dofs()] = float(settings.out_of_plane_prior_weight)
    w[clavicle_dofs()] = float(settings.clavicle_prior_weight)
    if settings.swing_prior_weight is not None:
        w[swing_dofs()] = float(settings.swing_prior_weight)
    return w


def torque_weights(settings):
    """Factor (31,) on ``torque_weight`` of each actuated dof's torque (``DOF_NAMES[6:]``).

    1 but on the shoulders (``SHOULDER_BONES``): ``shoulder_torque_factor`` (None: 1).
    """
    factor = 1.0 if settings.shoulder_torque_factor is None else float(settings.shoulder_torque_factor)
    return np.array([factor if d.split(".")[0] in SHOULDER_BONES else 1.0 for d in DOF_NAMES[6:]])


def firm_settings(settings):
    """``settings`` with the limbs' swing pulled as firmly as the other dofs
    (``swing_prior_weight`` None): the pass that finds the basin (``relax.py``)."""
    return replace(settings, swing_prior_weight=None)


def dof_groups():
    """Indices of the fine-resolution dofs (root, legs) and of the coarse ones (upper body)."""
    leg_bones = ("femur", "tibia", "metatarsal")
    fine = [i for i, d in enumerate(DOF_NAMES) if d.startswith("root.") or d.split(".")[0] in leg_bones]
    coarse = [i for i in range(N_DOFS) if i not in fine]
    return np.array(fine), np.array(coarse)
