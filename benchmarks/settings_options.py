"""The options the benchmarks share: the interpolation settings (``--key-poses``,
``--force-rate``, ``--set NAME=VALUE``) and the ``Settings`` overrides they ask for; how the
recordings' floor is placed and their ground contacts labelled (``--floor``, ``--contact-tol``,
``--contact-above-stance``)."""

import sys


def add_settings_options(parser, key_pose_modes, what):
    """Add the three options to ``parser``; ``what`` names the settings in the help."""
    parser.add_argument("--key-poses", choices=key_pose_modes, default=None,
                        help=f"{what}'s Settings.key_poses (default: the Settings default)")
    parser.add_argument("--force-rate", type=float, default=None,
                        help=f"{what}'s Settings.force_rate_weight (default: the Settings default, 0)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help=f"any other Settings field of {what} (a number), e.g. loosen_px_factor=1.5")


def settings_overrides(args):
    """``{field: value}`` of the options given, or None (after an error line) for a bad ``--set``."""
    out = {}
    if args.key_poses is not None:
        out["key_poses"] = args.key_poses
    if args.force_rate is not None:
        out["force_rate_weight"] = args.force_rate
    for item in args.set:
        name, _, value = item.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            print(f"error: --set {item}: expected NAME=NUMBER", file=sys.stderr)
            return None
    return out


def add_contact_options(parser):
    """Add the floor and contact-labelling options (the loaders' ``floor`` and
    ``solvers.scenes.detect_ground_contacts``)."""
    parser.add_argument("--floor", choices=("lowest", "flat"), default="lowest",
                        help="put the recordings' floor under their lowest slow sole (default) or "
                             "where their feet stand flat")
    parser.add_argument("--contact-tol", type=float, default=None, metavar="M",
                        help="label a foot point in ground contact within M metres of the floor "
                             "(default: the loaders' 0.05)")
    parser.add_argument("--contact-above-stance", action="store_true",
                        help="measure --contact-tol above each foot point's own stance level, "
                             "not above the floor")


def contact_options(args):
    """The loaders' ``contact_options`` for the options given (None: their defaults)."""
    out = {}
    if args.contact_tol is not None:
        out["height_tol_m"] = float(args.contact_tol)
    if args.contact_above_stance:
        out["above_stance"] = True
    return out or None


def add_pose_prior_option(parser):
    """Add ``--pose-prior``: the actors' ``pose_prior`` in the generated captures."""
    from solvers.formats.capture_parse import POSE_PRIORS
    parser.add_argument("--pose-prior", choices=POSE_PRIORS, default=None,
                        help="the actor's pose_prior for the keyframe stage (default: the capture's "
                             "default, \"learnt\")")


def set_pose_prior(doc, kind):
    """Write ``kind`` (None: leave the default) as every actor's ``pose_prior`` of capture ``doc``."""
    if kind is not None:
        for actor in doc["actors"]:
            actor["pose_prior"] = kind
    return doc
