"""Long-lived solver process: ``python -m solvers serve``.

Python start-up, the imports and the construction of the casadi Functions
are paid once; then every request is a warm-started segment re-solve
(``reconstruct --from``) of well under a second of set-up.  The add-on keeps
one such process per Blender session (IPOPT is never loaded inside Blender).

Protocol: one JSON object per line, UTF-8, both ways.

Requests (stdin)::

    {"id": 7, "op": "resolve", "capture": "CAPTURE.json", "previous": "PREVIOUS.json",
     "output": "RESULT.json", "frames": [20, 40], "refit_keys": [30]}
    {"op": "cancel"}        abort the running solve (the server stays)
    {"id": 8, "op": "ping"}
    {"op": "shutdown"}      (or end of stdin) exit once the running solve is over

``frames`` is ``[lo, hi]`` or the text ``"lo..hi"``; ``refit_keys``, ``mu`` (the
ground friction, as ``reconstruct --mu``), ``force_rate`` (as ``reconstruct
--force-rate``) and ``soft_ends`` (as ``reconstruct --soft-ends``) are optional.  Answers (stdout), each with the request's ``id``::

    {"event": "ready", "pid": 123, "warm_s": 0.4,
     "frame_functions": "compiled with the extension"}           once, at start
    {"id": 7, "event": "progress", "fraction": 0.5, "text": "..."}
    {"id": 7, "event": "message", "level": "WARNING", "text": "..."}
    {"id": 7, "event": "done", "exit": 0, "status": "ok", "summary": "...",
     "output": "RESULT.json", "seconds": 0.61, "cpu_s": 0.58}
    {"id": 7, "event": "done", "exit": 2, "status": "invalid", "error": "--frames: ..."}
    {"id": 8, "event": "pong"}

``exit`` and the one-line ``error`` are those of the command line (0 ok, 1
failed or ``"cancelled"``, 2 invalid input naming the field); the result is
written atomically and only on success.  SIGINT aborts the running solve as
a cancel request does.  Nothing but protocol lines is written to stdout
(anything a library prints goes to stderr).
"""

import json
import os
import signal
import sys
import threading
import time

__all__ = ["main", "Server"]


class _JsonOutput:
    """The command line's Output, as JSON lines of one request."""

    def __init__(self, server, rid):
        self.server, self.rid = server, rid
        self.error = ""
        self.summary = ""

    def message(self, level, text):
        self.server.send({"id": self.rid, "event": "message", "level": level, "text": str(text)})

    def progress(self, fraction, text):
        self.server.send({"id": self.rid, "event": "progress", "fraction": round(float(fraction), 4),
                          "text": str(text)})

    def fail(self, text):
        self.error = str(text)

    def done(self, text):
        self.summary = str(text)


def save_compact(path, result):
    """:func:`solvers.formats.save_result` without the indentation (five times faster to write;
    the same document)."""
    from .formats import parse_result, result_to_dict, write_text_atomic
    doc = result_to_dict(result)
    parse_result(doc)
    write_text_atomic(path, json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n")


def warm_up():
    """Import the solvers and build (or load) the casadi Functions a re-solve uses."""
    from .interpolation import framemodel, resolve  # noqa: F401
    from .interpolation import transcription  # noqa: F401
    from .interpolation.oracle import point_hessian_function
    from .keyframes import fit
    framemodel.frame_functions(())
    # the points' second derivatives (the image term's residual curvature, switched on in a
    # segment whose objective rises), from the disk cache
    point_hessian_function()
    fit._mapped(1)
    # IPOPT's plugin and MUMPS load with the first solve: pay it here, on a toy program
    import casadi as ca
    x = ca.MX.sym("x", 2)
    toy = ca.nlpsol("warm_up", "ipopt", {"x": x, "f": ca.sumsqr(x - 1), "g": x[0] + x[1]},
                    {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes",
                                                    "linear_solver": "mumps"}})
    toy(x0=[0, 0], lbg=0, ubg=2, lbx=[0, 0], ubx=[2, 2])


class Server:
    """Read requests, run one solve at a time in a worker thread, answer in JSON lines.

    Parameters
    ----------
    stdin, stdout : file
        Text streams of the protocol.
    """

    def __init__(self, stdin, stdout):
        self.stdin, self.stdout = stdin, stdout
        self._lock = threading.Lock()
        self._worker = None
        self._cancel = None
        self._current = None
        self._running = False

    def send(self, obj):
        line = json.dumps(obj, separators=(",", ":"), allow_nan=False, default=str)
        with self._lock:
            self.stdout.write(line + "\n")
            self.stdout.flush()

    @property
    def busy(self):
        return self._running

    def cancel(self):
        """Abort the running solve (if any)."""
        if self._cancel is not None:
            self._cancel.set()

    def serve(self):
        for line in self.stdin:
            line = line.strip()
            if not line:
                continue
            try:
                req = json.loads(line)
                if not isinstance(req, dict):
                    raise ValueError("a request is a JSON object")
            except ValueError as e:
                self.send({"id": None, "event": "done", "exit": 2, "status": "invalid",
                           "error": f"request: not a JSON object ({e})"})
                continue
            op = req.get("op")
            rid = req.get("id")
            if op == "cancel":
                self.cancel()
            elif op == "ping":
                self.send({"id": rid, "event": "pong", "busy": self.busy})
            elif op == "shutdown":
                break
            elif op == "resolve":
                if self.busy:
                    self.send({"id": rid, "event": "done", "exit": 2, "status": "invalid",
                               "error": f"request {rid}: a solve is running (request "
                                        f"{self._current}); send cancel first"})
                    continue
                self._cancel = threading.Event()
                self._current = rid
                self._running = True
                self._worker = threading.Thread(target=self._run, args=(req, self._cancel),
                                                name="videomocap-solve", daemon=True)
                self._worker.start()
            else:
                self.send({"id": rid, "event": "done", "exit": 2, "status": "invalid",
                           "error": f"op: unknown operation {op!r} (resolve, cancel, ping, shutdown)"})
        if self._worker is not None:
            self._worker.join()

    def _run(self, req, cancel):
        from . import cli

        rid = req.get("id")
        out = _JsonOutput(self, rid)
        t0, c0 = time.perf_counter(), time.process_time()
        status = cli.EXIT_OK
        runner = cli._Runner(out, None, cancel, False)
        try:
            status = self._resolve(req, out, runner)
        except cli._Exit as e:
            out.fail(e.text)
            status = e.status
        except Exception as e:  # noqa: BLE001 (a server answers, it does not die)
            out.fail(f"internal error: {type(e).__name__}: {e}")
            status = cli.EXIT_FAILED
        self._running = False
        answer = {"id": rid, "event": "done", "exit": int(status),
                  "seconds": round(time.perf_counter() - t0, 4),
                  "cpu_s": round(time.process_time() - c0, 4)}
        if status == cli.EXIT_OK:
            answer.update(status="ok", summary=out.summary, output=req.get("output"))
        else:
            kind = "invalid" if status == cli.EXIT_INVALID else \
                "cancelled" if cancel.is_set() else "failed"
            answer.update(status=kind, error=out.error)
        self.send(answer)

    def _resolve(self, req, out, runner):
        from . import cli

        def need(key):
            v = req.get(key)
            if not isinstance(v, str) or not v:
                raise cli._Exit(cli.EXIT_INVALID, f"{key}: a file path is required")
            return v

        capture_path, previous_path, output = need("capture"), need("previous"), need("output")
        frames = req.get("frames")
        try:
            if isinstance(frames, str):
                frames = cli.parse_frames(frames)
            elif isinstance(frames, list) and len(frames) == 2 and all(isinstance(v, int) for v in frames):
                frames = cli.parse_frames(f"{frames[0]}..{frames[1]}")
            else:
                raise ValueError(f"expected [LO, HI] or \"LO..HI\", got {frames!r}")
        except ValueError as e:
            raise cli._Exit(cli.EXIT_INVALID, f"frames: {e}") from None
        refit = req.get("refit_keys") or []
        if not isinstance(refit, list) or not all(isinstance(v, int) for v in refit):
            raise cli._Exit(cli.EXIT_INVALID, "refit_keys: expected a list of frame numbers")
        mu = req.get("mu")
        if mu is not None and not (isinstance(mu, (int, float)) and not isinstance(mu, bool)
                                   and 0 < mu < 1e3):
            raise cli._Exit(cli.EXIT_INVALID, f"mu: expected a positive friction coefficient, got {mu!r}")
        rate = req.get("force_rate")
        if rate is not None and not (isinstance(rate, (int, float)) and not isinstance(rate, bool)
                                     and 0 <= rate < 1e6):
            raise cli._Exit(cli.EXIT_INVALID, f"force_rate: expected a weight >= 0 (as reconstruct "
                                              f"--force-rate), got {rate!r}")
        soft = req.get("soft_ends")
        if soft is not None and not (isinstance(soft, (int, float)) and not isinstance(soft, bool)
                                     and 0 <= soft < 10):
            raise cli._Exit(cli.EXIT_INVALID, f"soft_ends: expected seconds >= 0 (as reconstruct "
                                              f"--soft-ends), got {soft!r}")
        settings = {}
        if mu is not None:
            settings["mu"] = float(mu)
        if rate is not None:
            settings["force_rate_weight"] = float(rate)
        if soft is not None:
            settings["contact_soft_ends_s"] = float(soft)
            if soft == 0:
                settings["contact_roll_off_s"] = 0.0      # as reconstruct --soft-ends 0
                settings["toe_roll_s"] = 0.0
        capture = cli._load(capture_path, "capture")
        runner.source = capture_path
        cli._check_output(output, capture_path)
        previous = cli._load(previous_path, "result")
        result = cli.resolve_document(runner, capture, previous, frames, refit, previous_path,
                                      settings=settings or None)
        runner.save("interpolation", save_compact, output, result)
        spans = ", ".join(f"{a.name} frames {a.diagnostics['resolved_frames'][0]}.."
                          f"{a.diagnostics['resolved_frames'][1]}" for a in result.actors)
        out.done(f"re-solved {spans}: {cli._summary(result, output)}")
        return cli.EXIT_OK


def main(warm=True, handle_signals=False, stdin=None, stdout=None):
    """Run the server until shutdown or end of input; return the exit status (0)."""
    if stdout is None:
        # The protocol keeps the real stdout; file descriptor 1 becomes stderr, so
        # whatever a library prints (IPOPT's banner...) cannot break a line.
        stdout = os.fdopen(os.dup(1), "w", encoding="utf-8", buffering=1)
        sys.stdout.flush()
        os.dup2(2, 1)
        sys.stdout = sys.stderr
    if stdin is None:
        stdin = sys.stdin
    server = Server(stdin, stdout)
    if handle_signals:
        signal.signal(signal.SIGINT, lambda *_: server.cancel())
    t0 = time.perf_counter()
    mode = None
    if warm:
        try:
            warm_up()
            from .interpolation import framemodel
            mode = framemodel.frame_mode()
        except Exception as e:  # noqa: BLE001 (the first request reports it properly)
            print(f"warning: warm-up failed: {type(e).__name__}: {e}", file=sys.stderr)
    server.send({"event": "ready", "pid": os.getpid(), "warm_s": round(time.perf_counter() - t0, 3),
                 "frame_functions": mode})
    server.serve()
    return 0
