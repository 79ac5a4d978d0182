"""Physically based motion interpolation between key poses (paper §5.2).

Between consecutive keyframes every degree of freedom is a clamped cubic
B-spline whose end controls are the key poses; the ground and fixed contacts
carry forces; the six unactuated root rows of the equations of motion hold
exactly at every frame; the motion fits every 2D observation.  Modules, in the
order the pipeline uses them:

``bspline``        the spline basis with exact derivatives;
``problem``        the problem statement: what is known, weights, contact
                   schedule, hard-case checks;
``dynamics_link``  the skeleton's inverse dynamics as casadi Functions (from
                   ``solvers.dynamics``);
``framemodel``     the per-frame casadi model: kinematics, projection, root
                   rows and joint torques;
``shipped_frames`` its Functions compiled to C, as the Linux extension ships them;
``transcription``  one segment as a casadi/IPOPT nonlinear program;
``solve``          segments in parallel (a process pool), with cancellation;
``init``           the starting motion propagated from the keyframes;
``resimulate``     forward simulation of the torques and forces;
``resolve``        the warm-started re-solve of a frame range (refinement);
``pipeline``       :func:`interpolate`, the stage the command line calls.

Design notes and measured figures: ``docs/design/interpolation.md``.
"""
