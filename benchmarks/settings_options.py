"""The interpolation-settings options the benchmarks share: ``--key-poses``, ``--force-rate``
and ``--set NAME=VALUE``, and the ``Settings`` overrides they ask for."""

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
