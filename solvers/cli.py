"""Command line: ``python -m solvers track|reconstruct|check|serve ...``.

``reconstruct CAPTURE -o RESULT --from PREVIOUS --frames LO..HI`` re-solves
only the segments overlapping frames LO..HI from a previous result (bone
lengths, camera and key poses held; no keyframe stage) and writes the whole
motion with those frames replaced.  ``serve`` is the long-lived form of the
same (``solvers/serve.py``): one JSON request per stdin line.

Exit status: 0 success; 1 solving failed (one ``error:`` line says why);
2 invalid input (one line naming the file and field, no traceback).  Results
are written atomically and only on success.  With ``--progress`` every stderr
line is machine-readable: ``PROGRESS <fraction> <text>``, ``INFO <text>``,
``WARNING <text>``, ``ERROR <text>`` (the add-on's subprocess runner reads them).
"""

import argparse
import os
import signal
import sys
import threading
import time
import traceback

from . import stages as stage_registry

EXIT_OK, EXIT_FAILED, EXIT_INVALID = 0, 1, 2


class _Exit(Exception):
    """Stop the command with an exit status and one line."""

    def __init__(self, status, text):
        super().__init__(text)
        self.status, self.text = status, text


class Output:
    """Print messages, progress and the final line in the chosen style.

    Parameters
    ----------
    quiet : bool
        Print only the final error line.
    progress : bool
        Machine-readable stderr lines (``PROGRESS``, ``INFO``, ...).
    stdout, stderr : file, optional
    """

    def __init__(self, quiet=False, progress=False, stdout=None, stderr=None):
        self.quiet, self.machine = quiet, progress
        self.stdout = stdout or sys.stdout
        self.stderr = stderr or sys.stderr

    def _line(self, stream, text):
        stream.write(" ".join(str(text).split()) + "\n")
        stream.flush()

    def message(self, level, text):
        """Show one log message."""
        if self.machine:
            self._line(self.stderr, f"{level} {text}")
        elif not self.quiet:
            self._line(self.stderr, f"{level.lower()}: {text}")

    def progress(self, fraction, text):
        """Show progress (``--progress`` only)."""
        if self.machine:
            self._line(self.stderr, f"PROGRESS {fraction:.3f} {text}")

    def fail(self, text):
        """Show the final error line (always)."""
        self._line(self.stderr, f"ERROR {text}" if self.machine else f"error: {text}")

    def done(self, text):
        """Show the success summary on stdout."""
        if not self.quiet:
            self._line(self.stdout, text)


def build_parser():
    """Return the argument parser of ``python -m solvers``."""
    p = argparse.ArgumentParser(prog="python -m solvers",
                                description="VideoMocap solvers: 2D tracking and physically based "
                                            "3D reconstruction from a capture document.")
    common = argparse.ArgumentParser(add_help=False)
    g = common.add_mutually_exclusive_group()
    g.add_argument("--quiet", action="store_true", help="print nothing but errors")
    g.add_argument("--progress", action="store_true",
                   help="machine-readable progress and messages on stderr (PROGRESS <fraction> <text>)")
    common.add_argument("--traceback", action="store_true",
                        help="print the traceback of an internal error")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    t = sub.add_parser("track", parents=[common], help="track points in 2D between keyframes",
                       description="Track the actors' track_points between keyframes; write the capture "
                                   "with added 'track' observations.")
    t.add_argument("capture", metavar="CAPTURE.json")
    t.add_argument("-o", "--output", required=True, metavar="TRACKED.json")
    t.add_argument("--segments", metavar="LO..HI", default=None,
                   help="re-track only the segments between keyframes that overlap clip frames "
                        "LO..HI (or one frame N: the segment holding it, both segments at a "
                        "keyframe; or 'stale': the segments with a drag newer than their tracking); "
                        "every other segment keeps the input's track observations")

    r = sub.add_parser("reconstruct", parents=[common], help="reconstruct 3D motion, torques and forces",
                       description="Reconstruct the keyframe poses and (with --stage all) the physically "
                                   "based motion between them; write a result document. With --from "
                                   "PREVIOUS.json --frames LO..HI: re-solve only the segments between "
                                   "keyframes that overlap LO..HI, warm-started from PREVIOUS (a physics "
                                   "result of the same capture) with its bone lengths, camera and key poses "
                                   "held; the output is the whole motion with only those frames replaced "
                                   "(exit 2 with one line naming --frames or --from for bad input).")
    r.add_argument("capture", metavar="CAPTURE.json")
    r.add_argument("-o", "--output", required=True, metavar="RESULT.json")
    r.add_argument("--stage", choices=("keyframes", "all"), default=None,
                   help="keyframes: key poses only; all (default): keyframes and interpolation")
    r.add_argument("--shoes", action="store_true",
                   help="the actors wear shoes: their heels and balls stand 3 cm above the bare-foot "
                        "estimate (a trainer's sole), for every actor whose capture gives neither "
                        "sole_heights_m nor footwear_lift_m")
    r.add_argument("--mu", type=float, default=None, metavar="MU",
                   help="ground friction coefficient of the physics (default 0.8)")
    r.add_argument("--key-poses", choices=("auto", "hard", "refit", "soft"), default=None,
                   help="auto (default): refit when the keyframe result gives its key poses' "
                        "uncertainty (the keyframe stage does for points placed by hand), else hard; "
                        "hard: the key poses are held exactly and the segments between them solved "
                        "apart, in parallel; refit: each segment first solved with its key poses as "
                        "priors, each key pose then moved to the mean of its segments' and held "
                        "(better forces and contacts from estimated key poses, about 1.5x the time); "
                        "soft: the key poses solved with the whole motion in one program (slowest)")
    r.add_argument("--force-rate", type=float, default=None, metavar="W",
                   help="weight of the penalty on how fast the total contact force changes (default: "
                        "10 for an actor whose contacts leave no frame in the air, such as a walk, 0 for "
                        "one that jumps or runs; 0 turns it off; 15 smooths the spikes at heel strikes "
                        "and lifts further; never across a landing from flight or a take-off)")
    r.add_argument("--continuity", choices=("auto", "position", "velocity"), default=None,
                   help="auto (default): segments meet at the keyframes' poses, and are solved again "
                        "with the velocity continuous where their contact forces do not carry the "
                        "body's weight (a run with keyframes mid-stance); velocity: continuous in "
                        "velocity at every keyframe (slower); position: meet at the poses only")
    r.add_argument("--soft-ends", type=float, default=None, metavar="S",
                   help="how long (s) the first and last frames of a contact that hands the weight "
                        "over may find the foot above the floor, not pushing (default 0.03, and 0.10 "
                        "before a held key pose whose foot has already lifted; a ball pushing off "
                        "into a flight rolls up about its toe tip over its last 0.10 s); 0 holds "
                        "every marked contact frame")
    r.add_argument("--loosen", type=float, default=None, metavar="F",
                   help="a segment whose motion reprojects more than F times the pixel noise from "
                        "the images is solved again with a fifth of the smoothing (default 1.5; 0: "
                        "never, one smoothing weight for all, as in the paper)")
    r.add_argument("--from", dest="previous", metavar="PREVIOUS.json", default=None,
                   help="re-solve from this previous result (of the same capture, with physics): "
                        "its bone lengths, camera and key poses are held, only the segments "
                        "overlapping --frames are solved again (warm-started from it), every "
                        "other frame is copied unchanged")
    r.add_argument("--frames", metavar="LO..HI", default=None,
                   help="with --from: the clip frames whose segments are re-solved (LO..HI, or "
                        "one frame N: the segment holding it, both segments at a keyframe)")
    r.add_argument("--refit-keys", metavar="F,F", default="",
                   help="with --from: keyframes whose pose is fitted again to their annotation "
                        "(bone lengths held); keyframes the previous result lacks always are")

    v = sub.add_parser("serve", parents=[common], help="long-lived solver: JSON requests on stdin",
                       description="Answer one JSON request per stdin line with JSON lines on stdout "
                                   "(progress, messages, then the outcome); see solvers/serve.py. "
                                   "A {\"op\": \"cancel\"} line or SIGINT aborts the current solve and "
                                   "keeps the server running.")
    v.add_argument("--no-warm", action="store_true",
                   help="do not build the solver's functions before the first request")

    c = sub.add_parser("check", parents=[common], help="validate a capture or result document",
                       description="Validate a capture or result document and print a summary.")
    c.add_argument("document", metavar="FILE.json")
    return p


def _load(path, kind):
    from .formats import DocumentError, load_capture, load_result

    try:
        return load_capture(path) if kind == "capture" else load_result(path)
    except DocumentError as e:
        raise _Exit(EXIT_INVALID, f"{path}: {e}") from None
    except OSError as e:
        raise _Exit(EXIT_INVALID, f"{path}: cannot read the file ({e.strerror or e})") from None


def _check_output(output, source):
    # Checked before solving: a run of minutes must not end on an unwritable path.
    out = os.path.abspath(output)
    folder = os.path.dirname(out)
    if not os.path.isdir(folder):
        raise _Exit(EXIT_INVALID, f"-o {output}: the folder {folder} does not exist")
    if os.path.isdir(out):
        raise _Exit(EXIT_INVALID, f"-o {output}: is a folder; give a file name")
    if not os.access(folder, os.W_OK):
        raise _Exit(EXIT_INVALID, f"-o {output}: the folder {folder} is not writable")
    if os.path.exists(out) and os.path.samefile(out, source):
        raise _Exit(EXIT_INVALID, f"-o {output}: would overwrite the input {source}; "
                                  "write to another file (annotations are never overwritten)")


class _Runner:
    """Run stages with one log, turning their outcomes into exit statuses."""

    def __init__(self, out, registry, cancel, show_traceback):
        from .log import Log

        self.out, self.registry, self.cancel = out, registry, cancel
        self.show_traceback = show_traceback
        self.source = ""
        self.log = Log(progress=out.progress, cancel=cancel, on_message=out.message)

    def load(self, name):
        try:
            return stage_registry.get_stage(name, self.registry)
        except stage_registry.StageNotBuilt as e:
            raise _Exit(EXIT_FAILED, str(e)) from None

    def run(self, name, fn, args, span):
        from .errors import SolveError
        from .formats import DocumentError
        from .log import Cancelled

        log = self.log.sub(*span)
        log.progress(0.0, f"{name}: start")
        t0 = time.perf_counter()
        try:
            value = fn(*args, log)
        except _Exit:
            raise
        except SolveError as e:
            raise _Exit(EXIT_FAILED, f"{name} failed: {e}") from None
        except Cancelled:
            raise _Exit(EXIT_FAILED, f"{name}: cancelled by the user") from None
        except DocumentError as e:
            raise _Exit(EXIT_INVALID, f"{self.source}: {e}") from None
        except Exception as e:
            self.internal(name, e)
        if self.cancel.is_set():
            raise _Exit(EXIT_FAILED, f"{name}: cancelled by the user")
        log.progress(1.0, f"{name}: done")
        return value, time.perf_counter() - t0

    def internal(self, name, e):
        if self.show_traceback:
            traceback.print_exception(e, file=self.out.stderr)
        hint = "" if self.show_traceback else " (rerun with --traceback for details)"
        raise _Exit(EXIT_FAILED, f"internal error in {name}: {type(e).__name__}: {e}{hint}") from None

    def save(self, name, save, path, value):
        from .formats import DocumentError

        try:
            save(path, value)
        except DocumentError as e:
            raise _Exit(EXIT_FAILED, f"internal error: {name} produced an invalid document: {e}") from None
        except OSError as e:
            raise _Exit(EXIT_FAILED, f"cannot write {path}: {e.strerror or e}") from None
        except (TypeError, ValueError) as e:
            self.internal(name, e)


def _annotations(actor):
    # Everything the user made; a stage must hand it back unchanged.
    user = actor.observations.select(actor.observations.source != "track")
    return (actor.name, actor.mass_kg, actor.height_m, actor.keyframes, user, actor.bone_directions,
            actor.contacts, actor.track_points)


def _track_segments(text, capture):
    """``--segments`` -> ``"stale"`` or the ``range`` of clip frames whose segments are re-tracked.

    Exit 2 naming ``--segments`` when the text is not a range or the range
    overlaps no segment between keyframes of an actor with track points.
    """
    if str(text).strip() == "stale":
        return "stale"
    try:
        lo, hi = parse_frames(text)
    except ValueError as e:
        raise _Exit(EXIT_INVALID, f"--segments {text}: {e}") from None
    spans = [(a.keyframes[0], a.keyframes[-1]) for a in capture.actors
             if a.track_points and len(a.keyframes) >= 2]
    if not any(k0 <= hi and lo <= k1 for k0, k1 in spans):
        have = ", ".join(f"{k0}..{k1}" for k0, k1 in spans) or "none"
        raise _Exit(EXIT_INVALID, f"--segments {text}: frames {lo}..{hi} overlap no segment between "
                                  f"keyframes (the tracked actors' keyframes span {have})")
    return range(lo, hi + 1)


def _cmd_track(args, out, runner):
    from .formats import Capture, save_capture, validate_video
    from .formats import DocumentError
    from .formats._equality import equal

    capture = _load(args.capture, "capture")
    runner.source = args.capture
    _check_output(args.output, args.capture)
    try:
        validate_video(capture, runner.log)
    except DocumentError as e:
        raise _Exit(EXIT_INVALID, f"{args.capture}: {e}") from None
    fn = runner.load("track")
    if args.segments is not None:
        segments = _track_segments(args.segments, capture)
        whole = fn

        def fn(capture, log):
            return whole(capture, log, segments=segments)
    tracked, elapsed = runner.run("track", fn, (capture,), (0.0, 1.0))
    if not isinstance(tracked, Capture):
        raise _Exit(EXIT_FAILED, f"internal error: track returned {type(tracked).__name__}, not a Capture")
    if (len(tracked.actors) != len(capture.actors)
            or not all(equal(_annotations(a), _annotations(b)) for a, b in zip(capture.actors, tracked.actors))):
        raise _Exit(EXIT_FAILED, "internal error: track changed the user's annotations; nothing written")
    runner.save("track", save_capture, args.output, tracked)
    counts = ", ".join(f"{a.name} {int((a.observations.source == 'track').sum())}" for a in tracked.actors)
    out.done(f"tracked in {elapsed:.1f} s: track observations {counts} -> {args.output}")
    return EXIT_OK


def _check_converged(name, result, capture):
    from .formats import Result

    if not isinstance(result, Result):
        raise _Exit(EXIT_FAILED, f"internal error: {name} returned {type(result).__name__}, not a Result")
    expected = [a.name for a in capture.actors]
    if sorted(a.name for a in result.actors) != sorted(expected):
        raise _Exit(EXIT_FAILED, f"internal error: {name} returned actors "
                                 f"{[a.name for a in result.actors]}, expected {expected}")
    for a in result.actors:
        if not a.converged:
            status = a.status or "no status"
            why = a.diagnostics.get("message") or "no message"
            raise _Exit(EXIT_FAILED, f"{name} did not converge for actor {a.name!r} ({status}): {why}")


def _note_timing(result, name, seconds):
    for a in result.actors:
        timings = a.diagnostics.setdefault("timings_s", {})
        if isinstance(timings, dict):
            timings.setdefault(name, round(seconds, 3))


def _summary(result, path):
    parts = []
    for a in result.actors:
        text = f"{a.name}: {len(a.frames)} frames"
        if len(a.frames):
            text += f" {a.frames[0]}..{a.frames[-1]}"
        err = a.diagnostics.get("reprojection_px_mean")
        if isinstance(err, (int, float)) and not isinstance(err, bool):
            text += f", reprojection {err:.2f} px mean"
        parts.append(text)
    return "; ".join(parts) + f" -> {path}"


def parse_frames(text):
    """``"LO..HI"`` or ``"N"`` -> ``(lo, hi)``; ValueError naming what is wrong."""
    head, sep, tail = str(text).strip().partition("..")
    try:
        lo = int(head)
        hi = int(tail) if sep else lo
    except ValueError:
        raise ValueError(f"expected LO..HI (two frame numbers) or one frame, got {text!r}") from None
    if lo > hi:
        raise ValueError(f"{lo}..{hi}: LO must not exceed HI")
    return lo, hi


def _parse_keys(text):
    try:
        return [int(v) for v in str(text).replace(" ", "").split(",") if v]
    except ValueError:
        raise _Exit(EXIT_INVALID, f"--refit-keys: expected frame numbers separated by commas, "
                                  f"got {text!r}") from None


def _cmd_resolve(args, out, runner, capture):
    from .formats import save_result

    if args.stage == "keyframes":
        raise _Exit(EXIT_INVALID, "--stage keyframes: cannot be combined with --from (a re-solve "
                                  "keeps the previous key poses and solves the physics)")
    if args.frames is None:
        raise _Exit(EXIT_INVALID, "--frames: required with --from (the frames to re-solve, LO..HI)")
    try:
        frames = parse_frames(args.frames)
    except ValueError as e:
        raise _Exit(EXIT_INVALID, f"--frames: {e}") from None
    refit = _parse_keys(args.refit_keys)
    settings = _physics_settings(args)
    if "key_poses" in settings:
        raise _Exit(EXIT_INVALID, "--key-poses: cannot be combined with --from (a re-solve holds the "
                                  "previous result's key poses)")
    previous = _load(args.previous, "result")
    result = resolve_document(runner, capture, previous, frames, refit, args.previous, settings=settings)
    runner.save("interpolation", save_result, args.output, result)
    spans = ", ".join(f"{a.name} frames {a.diagnostics['resolved_frames'][0]}.."
                      f"{a.diagnostics['resolved_frames'][1]}" for a in result.actors)
    seconds = max(a.diagnostics["timings_s"].get("resolve", 0.0) for a in result.actors)
    out.done(f"re-solved {spans} in {seconds:.2f} s: {_summary(result, args.output)}")
    return EXIT_OK


def resolve_document(runner, capture, previous, frames, refit, previous_name="--from", settings=None):
    """Run the warm-started interpolation; ``_Exit`` on bad input or failure.

    ``settings``: interpolation settings to change (``{"mu": 0.5}``), as
    :func:`_physics_settings` returns them; None or ``{}``: the defaults.
    """
    fn = runner.load("interpolation")

    def stage(capture, previous, log):
        try:
            if not settings:
                return fn(capture, None, log, warm_start=previous, frames=frames, refit_keys=refit)
            from .interpolation.problem import Settings
            return fn(capture, None, log, Settings(**settings), warm_start=previous, frames=frames,
                      refit_keys=refit)
        except ValueError as e:
            field = getattr(e, "field", None)     # stages.py: a re-solve's bad input
            if field not in ("frames", "previous"):
                raise
            where = "--frames" if field == "frames" else previous_name
            raise _Exit(EXIT_INVALID, f"{where}: {e}") from None

    result, _elapsed = runner.run("interpolation", stage, (capture, previous), (0.0, 1.0))
    _check_converged("interpolation", result, capture)
    return result


def _cmd_reconstruct(args, out, runner):
    from .formats import save_result

    capture = _load(args.capture, "capture")
    if args.shoes:
        if args.previous is not None:
            raise _Exit(EXIT_INVALID, "--shoes: not with --from (a re-solve keeps the previous "
                                      "result's sole heights); run a new reconstruction")
        capture = _with_shoes(capture, out)
    if args.previous is not None:
        runner.source = args.capture
        _check_output(args.output, args.capture)
        return _cmd_resolve(args, out, runner, capture)
    if args.frames is not None or args.refit_keys:
        raise _Exit(EXIT_INVALID, "--frames: only with --from PREVIOUS.json (a re-solve)")
    args.stage = args.stage or "all"
    runner.source = args.capture
    _check_output(args.output, args.capture)
    names = ["keyframes"] if args.stage == "keyframes" else ["keyframes", "interpolation"]
    fns = [runner.load(n) for n in names]  # all before any runs: fail fast when one is missing
    settings = _physics_settings(args)
    if settings and len(fns) == 2:
        interpolation = fns[1]

        def with_settings(capture, keyframe_result, log):
            from .interpolation.problem import Settings
            return interpolation(capture, keyframe_result, log, Settings(**settings))

        fns[1] = with_settings
    spans = [(0.0, 1.0)] if len(names) == 1 else [(0.0, 0.2), (0.2, 1.0)]
    result, timings = None, []
    for name, fn, span in zip(names, fns, spans):
        inputs = (capture,) if result is None else (capture, result)
        result, elapsed = runner.run(name, fn, inputs, span)
        _check_converged(name, result, capture)
        _note_timing(result, name, elapsed)
        timings.append(f"{name} {elapsed:.1f} s")
    runner.save(names[-1], save_result, args.output, result)
    out.done(f"reconstructed ({', '.join(timings)}): {_summary(result, args.output)}")
    return EXIT_OK


def _with_shoes(capture, out):
    """``capture`` with the shoes' lift for the actors that say nothing of their feet."""
    import dataclasses

    from .skeleton import SHOE_LIFT_M

    actors = []
    for a in capture.actors:
        if a.sole_heights_m or a.footwear_lift_m:
            out.message("info", f"--shoes: actor {a.name!r} gives its own sole heights or footwear "
                                f"lift in the capture; those are kept")
            actors.append(a)
        else:
            actors.append(dataclasses.replace(a, footwear_lift_m=dict(SHOE_LIFT_M)))
    return dataclasses.replace(capture, actors=actors)


def _physics_settings(args):
    """The interpolation settings the options ask for (``{}``: the defaults); exit 2 when bad."""
    out = {}
    if args.mu is not None:
        if not (args.mu > 0 and args.mu < 1e3):
            raise _Exit(EXIT_INVALID, f"--mu {args.mu}: expected a positive friction coefficient (e.g. 0.8)")
        out["mu"] = float(args.mu)
    if args.key_poses is not None:
        out["key_poses"] = args.key_poses
    if args.force_rate is not None:
        if not args.force_rate >= 0:
            raise _Exit(EXIT_INVALID, f"--force-rate {args.force_rate}: expected a weight >= 0")
        out["force_rate_weight"] = float(args.force_rate)
    if args.continuity is not None:
        out["continuity"] = args.continuity
    if args.soft_ends is not None:
        if not 0 <= args.soft_ends < 10:
            raise _Exit(EXIT_INVALID, f"--soft-ends {args.soft_ends}: expected seconds >= 0 (e.g. 0.03, or 0)")
        out["contact_soft_ends_s"] = float(args.soft_ends)
        if args.soft_ends == 0:
            # "holds every marked contact frame": the roll-off before a lifted key pose too
            out["contact_roll_off_s"] = 0.0
            out["toe_roll_s"] = 0.0
    if args.loosen is not None:
        if not 0 <= args.loosen < 1e3:
            raise _Exit(EXIT_INVALID, f"--loosen {args.loosen}: expected a factor >= 0 (e.g. 1.5, or 0)")
        out["loosen_px_factor"] = float(args.loosen)
    return out


def _cmd_check(args, out, runner):
    from .formats import read_json, DocumentError, parse_capture, parse_result

    path = args.document
    try:
        doc = read_json(path)
        kind = doc.get("format") if isinstance(doc, dict) else None
        if isinstance(kind, str) and kind.startswith("videomocap.result/"):
            result = parse_result(doc)
            out.done(f"{path}: valid result, {_summary(result, path).rsplit(' -> ', 1)[0]}")
        else:
            capture = parse_capture(doc, os.path.dirname(os.path.abspath(path)))
            v = capture.video
            actors = "; ".join(f"{a.name}: {len(a.keyframes)} keyframes, {len(a.observations)} observations, "
                               f"{len(a.contacts)} contacts" for a in capture.actors)
            out.done(f"{path}: valid capture, {v.width}x{v.height} frames {v.frame_start}..{v.frame_end}; {actors}")
    except DocumentError as e:
        raise _Exit(EXIT_INVALID, f"{path}: {e}") from None
    except OSError as e:
        raise _Exit(EXIT_INVALID, f"{path}: cannot read the file ({e.strerror or e})") from None
    return EXIT_OK


def _install_cancel_handlers(event):
    # First Ctrl-C / SIGTERM asks the stage to stop at its next poll; a second one kills.
    def handler(signum, frame):
        if event.is_set():
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)
        event.set()

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, handler)


def main(argv=None, registry=None, handle_signals=False, stdout=None, stderr=None):
    """Run the command line; return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; defaults to ``sys.argv[1:]``.
    registry : dict, optional
        Stage name -> import path or callable, instead of ``stages.STAGES``.
    handle_signals : bool
        Turn SIGINT/SIGTERM into a cancellation request (main thread only).
    stdout, stderr : file, optional
        Streams for the summary and for messages.
    """
    args = build_parser().parse_args(argv)
    # FFmpeg's own log lines would break the one-line stderr contract.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    if args.command == "serve":
        from . import serve
        return serve.main(warm=not args.no_warm, handle_signals=handle_signals)
    out = Output(args.quiet, args.progress, stdout, stderr)
    cancel = threading.Event()
    if handle_signals:
        _install_cancel_handlers(cancel)
    runner = _Runner(out, registry, cancel, args.traceback)
    command = {"track": _cmd_track, "reconstruct": _cmd_reconstruct, "check": _cmd_check}[args.command]
    try:
        return command(args, out, runner)
    except _Exit as e:
        out.fail(e.text)
        return e.status
