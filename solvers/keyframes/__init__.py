"""Keyframe reconstruction (paper §4): bone lengths, 3D key poses, focal length.

From the 2D points annotated at the keyframes, the bone-direction hints and the
contacts, find the bone lengths, one 3D pose per keyframe and (when unknown)
the static camera's pose and the focal length (searched for exact points; with
noisy ones held at a normal lens's, which they cannot correct).  Modules, in the
order the pipeline runs them:

``problem``    the capture turned into arrays, with its validation;
``camera``     the keyframes' pinhole cameras (known, or static and unknown);
``density``    how long a randomly oriented bone looks (the depth likelihood);
``signfree``   step 1: keyframe depths and bone lengths without depth signs;
``signs``      depth signs from the hints, the others chosen by joint limits,
               contacts and likelihood; the first 3D poses on the image rays;
``world``      the ground plane and world frame of an unknown static camera;
``energy``     the energy of eq. (1) as residuals, with analytic Jacobians;
``lm``         a Levenberg–Marquardt solver on block-assembled normal equations;
``fit``        step 2: the constrained problem in the skeleton's coordinates;
``solve``      one actor's solve, step by step, with its diagnostics;
``pipeline``   :func:`solve_keyframes`, the stage the command line calls;
``vanishing``  the focal length from scene lines (the add-on's Focal Length
               from Lines), apart from the solve.

Design notes and measured figures: ``docs/design/keyframes.md``.
"""
