"""Background solver jobs: ``python -m solvers ...`` in a subprocess, read as it runs.

The solvers never run inside Blender's process: once casadi has loaded its
IPOPT plugin there, the real Blender 4.3 (Debian build, jemalloc) aborts at
quit (``munmap_chunk(): invalid pointer``).  A :class:`SolverJob` runs one or
more command lines of ``solvers/cli.py`` one after the other, each with
``--progress`` so that every stderr line is machine-readable
(``PROGRESS <fraction> <text>``, ``INFO``, ``WARNING``, ``ERROR``); two reader
threads put the lines on a queue and :meth:`SolverJob.poll` (called from a
modal operator's timer, or in a loop by :func:`run_blocking`) drains it.

The child process:

* is the Python running Blender (``sys.executable``: Blender's own Python in
  Blender, the venv's in the bpy module), started with ``-m solvers`` in the
  extension's root folder (the one holding ``solvers/``);
* sees exactly Blender's module path: ``PYTHONPATH`` is the extension root
  plus every existing entry of ``sys.path`` (the shared extensions
  site-packages with the wheels, Blender's numpy), ``PYTHONNOUSERSITE`` is set
  as Blender itself ignores the user site, and ``PYTHONHOME`` /
  ``PYTHONEXECUTABLE`` / ``PYTHONSTARTUP`` from the user's shell are dropped;
* runs in its own process group (POSIX), so cancelling also ends any worker
  processes it started.

Cancelling sends SIGTERM (the command line turns it into a cancellation
request polled by the stages; its exit status is 1), then kills the process
group after a grace period.  Nothing here touches Blender data: the caller
applies a job's output files once it has succeeded.

Segment re-solves go to one long-lived solver process instead
(:class:`SolverServer`, ``python -m solvers serve``, started on the first
re-solve and reused: Python start-up, imports and the casadi Functions are
paid once); a :class:`ServerJob` is one request to it, with the same
interface as a :class:`SolverJob` (poll, cancel, messages).  Cancelling sends
a ``cancel`` request: the server aborts the solve within an IPOPT iteration
and stays alive; if it does not answer within the grace period it is killed
(and started again by the next re-solve).

This module imports no ``bpy`` at module level; :func:`register` adds a
``load_pre`` handler that cancels a running job and stops the solver server
when another file is opened.
"""

import atexit
import itertools
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

__all__ = ["Step", "SolverJob", "JobError", "extension_root", "python_executable",
           "solver_environment", "parse_line", "run_blocking", "active_job", "start_job",
           "SolverServer", "ServerJob", "solver_server", "stop_solver_server", "kill_process_group",
           "PENDING", "RUNNING", "SUCCEEDED", "FAILED", "CANCELLED"]

PENDING, RUNNING, SUCCEEDED, FAILED, CANCELLED = ("PENDING", "RUNNING", "SUCCEEDED", "FAILED",
                                                  "CANCELLED")
FINISHED_STATES = (SUCCEEDED, FAILED, CANCELLED)
LEVELS = ("INFO", "WARNING", "ERROR")
# Seconds between SIGTERM and killing the process group: a stage polls for
# cancellation between iterations, an IPOPT iteration of a long segment can
# take a second or two.
CANCEL_GRACE_S = 3.0
# Lines of unexpected output (a traceback, an interpreter error) kept to explain a failure.
_TAIL_LINES = 12
_ENV_DROP = ("PYTHONHOME", "PYTHONEXECUTABLE", "PYTHONSTARTUP", "PYTHONINSPECT", "PYTHONSAFEPATH")


def kill_process_group(proc):
    """Kill a solver process and the workers it started (its process group on POSIX)."""
    if proc is None:
        return
    if os.name == "posix":
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            pass
    if proc.poll() is None:
        try:
            proc.kill()
        except OSError:
            pass


class JobError(RuntimeError):
    """A job could not be started (no Python found, a folder missing)."""


@dataclass
class Step:
    """One command line of a job.

    Attributes
    ----------
    label : str
        Shown to the user ("Track joints").
    args : list of str
        Arguments after ``python -m solvers`` (``--progress`` is added).
    output : str
        The file the step writes on success (checked to exist).
    weight : float
        Share of the job's progress bar.
    """

    label: str
    args: list
    output: str = ""
    weight: float = 1.0


@dataclass
class Outcome:
    """How one step ended."""

    label: str
    returncode: int
    error: str = ""
    summary: str = ""
    seconds: float = 0.0


def extension_root():
    """The folder holding ``solvers/`` and ``videomocap_addon/`` (the extension's root)."""
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _is_python(path):
    name = os.path.basename(path).lower()
    return bool(path) and os.path.isfile(path) and name.startswith("python")


def python_executable():
    """The Python interpreter to run the solvers with: the one running Blender.

    ``sys.executable`` in Blender 4.2+ (``bpy.app.binary_path_python`` is gone)
    and in the bpy module (the venv's Python).  When it is not a Python (an
    embedding that leaves it at the host program), the interpreter of the same
    version next to ``sys.exec_prefix`` or on ``PATH``.

    Raises
    ------
    JobError
        No interpreter was found.
    """
    if _is_python(sys.executable):
        return sys.executable
    version = f"{sys.version_info[0]}.{sys.version_info[1]}"
    names = (f"python{version}", f"python{sys.version_info[0]}", "python")
    if os.name == "nt":
        names = ("python.exe",)
    for prefix in dict.fromkeys((sys.exec_prefix, sys.base_exec_prefix, sys.prefix)):
        for sub in ("bin", ""):
            for name in names:
                candidate = os.path.join(prefix, sub, name)
                if _is_python(candidate):
                    return candidate
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    raise JobError(f"cannot find the Python {version} interpreter of this Blender "
                   f"(sys.executable is {sys.executable!r}): the solvers need it to run")


def solver_environment(root=None, paths=None, base=None):
    """Environment of the solver process: Blender's module path, nothing of the shell's Python.

    Parameters
    ----------
    root : str, optional
        The extension root (default :func:`extension_root`), put first.
    paths : list of str, optional
        Module folders (default ``sys.path``); entries that do not exist are left out.
    base : dict, optional
        Environment to start from (default ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    for key in _ENV_DROP:
        env.pop(key, None)
    root = extension_root() if root is None else root
    entries = [root]
    for p in (sys.path if paths is None else paths):
        if p and os.path.isdir(p) and os.path.abspath(p) not in entries:
            entries.append(os.path.abspath(p))
    env["PYTHONPATH"] = os.pathsep.join(entries)
    env["PYTHONNOUSERSITE"] = "1"
    env["PYTHONIOENCODING"] = "utf-8"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def parse_line(line):
    """Parse one stderr line of ``--progress``: ``(kind, fraction, text)``.

    ``kind`` is ``"PROGRESS"`` (fraction in [0, 1]), ``"INFO"``, ``"WARNING"``,
    ``"ERROR"`` (fraction None), or ``"OTHER"`` for anything else (a traceback,
    an interpreter message), whose text is the line itself.
    """
    line = line.rstrip("\r\n")
    head, _, rest = line.partition(" ")
    if head == "PROGRESS":
        number, _, text = rest.partition(" ")
        try:
            fraction = min(max(float(number), 0.0), 1.0)
        except ValueError:
            return "OTHER", None, line
        return "PROGRESS", fraction, text
    if head in LEVELS:
        return head, None, rest
    return "OTHER", None, line


def _reader(stream, name, out):
    try:
        for line in stream:
            out.put((name, line))
    except (OSError, ValueError):
        pass  # the pipe closed under us: the process is gone
    finally:
        out.put((name, None))


class SolverJob:
    """Run :class:`Step` command lines one after the other, without blocking.

    Parameters
    ----------
    steps : list of Step
    workdir : str
        Folder of the job's files; removed by :meth:`cleanup` unless ``keep``.
    title : str
        What the user started ("Key Poses"), for messages.
    root, python, env : optional
        Overrides of :func:`extension_root`, :func:`python_executable`,
        :func:`solver_environment` (scripts, tests).
    keep : bool
        Keep ``workdir`` on :meth:`cleanup`.

    Attributes
    ----------
    state : str
        ``PENDING``, ``RUNNING``, ``SUCCEEDED``, ``FAILED`` or ``CANCELLED``.
    fraction : float
        Progress of the whole job in [0, 1].
    status : str
        The latest progress text ("keyframes: start").
    messages : list of (str, str)
        ``(level, text)`` the solvers logged (INFO, WARNING, ERROR), in order.
    outcomes : list of Outcome
        One per finished step.
    error : str
        Why the job failed or was cancelled (one line), else "".
    """

    def __init__(self, steps, workdir, title="Solve", root=None, python=None, env=None, keep=False):
        if not steps:
            raise ValueError("a job needs at least one step")
        self.steps = list(steps)
        self.workdir = workdir
        self.title = title
        self.root = extension_root() if root is None else root
        self._python = python
        self._env = env
        self.keep = keep
        self.state = PENDING
        self.fraction = 0.0
        self.status = ""
        self.messages = []
        self.outcomes = []
        self.error = ""
        self.returncode = None
        self._index = -1
        self._proc = None
        self._queue = None
        self._open_streams = 0
        self._tail = []
        self._step_error = ""
        self._summary = ""
        self._started = 0.0
        self._cancel_deadline = None
        self._total = sum(max(s.weight, 0.0) for s in self.steps) or 1.0

    # ------------------------------------------------------------ state

    @property
    def finished(self):
        """True once the job succeeded, failed or was cancelled."""
        return self.state in FINISHED_STATES

    @property
    def step(self):
        """The running (or last) step, or None before :meth:`start`."""
        return self.steps[self._index] if 0 <= self._index < len(self.steps) else None

    @property
    def pid(self):
        """Process id of the running step's solver process, or None."""
        return self._proc.pid if self._proc is not None else None

    def is_process_alive(self):
        """True while a solver process of this job runs."""
        return self._proc is not None and self._proc.poll() is None

    def headline(self):
        """One line for a status bar: title, step, percentage, latest text."""
        step = self.step
        parts = [self.title]
        if step is not None and len(self.steps) > 1:
            parts.append(f"{step.label} ({self._index + 1}/{len(self.steps)})")
        parts.append(f"{100.0 * self.fraction:.0f}%")
        if self.state == RUNNING and self._cancel_deadline is not None:
            parts.append("cancelling...")
        elif self.status:
            parts.append(self.status)
        return " - ".join(parts)

    # ------------------------------------------------------------ running

    def start(self):
        """Start the first step. Raises :class:`JobError` when it cannot start."""
        if self.state != PENDING:
            raise JobError(f"{self.title}: the job was already started")
        self.state = RUNNING
        self._start_next()
        return self

    def _command(self, step):
        python = self._python or python_executable()
        return [python, "-m", "solvers", *[str(a) for a in step.args], "--progress"]

    def _start_next(self):
        self._index += 1
        step = self.steps[self._index]
        env = self._env if self._env is not None else solver_environment(self.root)
        kwargs = {}
        if os.name == "posix":
            kwargs["start_new_session"] = True
        elif os.name == "nt":
            kwargs["creationflags"] = (getattr(subprocess, "CREATE_NO_WINDOW", 0)
                                       | getattr(subprocess, "CREATE_NEW_PROCESS_GROUP", 0))
        if not os.path.isdir(os.path.join(self.root, "solvers")):
            self._fail(f"{step.label}: the solvers are missing from {self.root}: reinstall "
                       "the VideoMocap extension")
            return
        try:
            self._proc = subprocess.Popen(
                self._command(step), cwd=self.root, env=env, stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, encoding="utf-8",
                errors="replace", bufsize=1, **kwargs)
        except (OSError, JobError) as err:
            self._fail(f"{step.label}: cannot start the solver process: {err}")
            return
        _running.add(self)
        self._queue = queue.Queue()
        self._open_streams = 2
        self._tail, self._step_error, self._summary = [], "", ""
        self._started = time.monotonic()
        for stream, name in ((self._proc.stdout, "stdout"), (self._proc.stderr, "stderr")):
            threading.Thread(target=_reader, args=(stream, name, self._queue),
                             name=f"videomocap-{name}", daemon=True).start()

    def _handle(self, name, line):
        if name == "stdout":
            text = line.strip()
            if text:
                self._summary = text
            return
        kind, fraction, text = parse_line(line)
        if kind == "PROGRESS":
            done = sum(max(s.weight, 0.0) for s in self.steps[:self._index])
            here = max(self.steps[self._index].weight, 0.0)
            self.fraction = max(self.fraction, min(1.0, (done + here * fraction) / self._total))
            if text:
                self.status = text
        elif kind == "OTHER":
            if line.strip():
                self._tail = (self._tail + [line.rstrip()])[-_TAIL_LINES:]
        else:
            self.messages.append((kind, text))
            if kind == "ERROR":
                self._step_error = text
            if text:
                self.status = text

    def poll(self):
        """Read what the solver printed, advance to the next step; return :attr:`finished`.

        Never blocks.  Kills the process group once a cancellation's grace
        period is over.
        """
        if self.state != RUNNING:
            return self.finished
        while True:
            try:
                name, line = self._queue.get_nowait()
            except queue.Empty:
                break
            if line is None:
                self._open_streams -= 1
            else:
                self._handle(name, line)
        if self._cancel_deadline is not None and time.monotonic() > self._cancel_deadline:
            self._kill()
        if self._open_streams > 0 or self._proc.poll() is None:
            return False
        self._step_done(self._proc.returncode)
        return self.finished

    def _step_done(self, code):
        step = self.steps[self._index]
        self.returncode = code
        self._reap_group()
        self._proc = None
        _running.discard(self)
        seconds = time.monotonic() - self._started
        if self._cancel_deadline is not None:
            self.outcomes.append(Outcome(step.label, code, "cancelled", "", seconds))
            self.state = CANCELLED
            self.error = f"{self.title}: cancelled by the user; nothing was changed"
            return
        if code == 0 and step.output and not os.path.isfile(step.output):
            code = 1
            self._step_error = f"the solver reported success but wrote no {os.path.basename(step.output)}"
        if code != 0:
            why = self._step_error or self._explain(code)
            self.outcomes.append(Outcome(step.label, code, why, self._summary, seconds))
            self._fail(f"{step.label} failed: {why}")
            return
        self.outcomes.append(Outcome(step.label, code, "", self._summary, seconds))
        if self._index + 1 < len(self.steps):
            self._start_next()
        else:
            self.fraction = 1.0
            self.state = SUCCEEDED

    def _explain(self, code):
        tail = [t for t in self._tail if t.strip()]
        last = tail[-1].strip() if tail else ""
        if code < 0:
            try:
                name = signal.Signals(-code).name
            except ValueError:
                name = f"signal {-code}"
            return f"the solver process was killed ({name})" + (f": {last}" if last else "")
        hint = f": {last}" if last else ""
        return f"the solver process exited with status {code}{hint}"

    def _fail(self, text):
        self.state = FAILED
        self.error = text
        _running.discard(self)

    # ------------------------------------------------------------ cancelling

    def cancel(self, wait=False, grace_s=CANCEL_GRACE_S):
        """Ask the solver to stop; the job ends ``CANCELLED`` and its output is ignored.

        Parameters
        ----------
        wait : bool
            Block until the process is gone (at most ``grace_s`` plus the kill).
        grace_s : float
            Seconds between SIGTERM and killing the process group.
        """
        if self.state == PENDING:
            self.state = CANCELLED
            self.error = f"{self.title}: cancelled before it started"
            return
        if self.state != RUNNING:
            return
        if self._cancel_deadline is None:
            self._cancel_deadline = time.monotonic() + grace_s
            self._signal(signal.SIGTERM if os.name == "posix" else None)
        if wait:
            while not self.poll():
                time.sleep(0.02)

    def _signal(self, sig):
        proc = self._proc
        if proc is None or proc.poll() is not None:
            return
        try:
            if sig is None:
                proc.terminate()
            else:
                proc.send_signal(sig)
        except OSError:
            pass

    def _kill(self):
        kill_process_group(self._proc)

    def _reap_group(self):
        # Workers a killed solver left behind share its process group.
        if os.name == "posix" and self._proc is not None and self._cancel_deadline is not None:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except OSError:
                pass

    def cleanup(self):
        """Stop the process if it still runs and remove the job's folder (unless ``keep``)."""
        if self.state == RUNNING:
            self.cancel(wait=True, grace_s=0.5)
        if not self.keep and self.workdir and os.path.isdir(self.workdir):
            shutil.rmtree(self.workdir, ignore_errors=True)

    # ------------------------------------------------------------ reporting

    def report_lines(self):
        """``(level, text)`` to replay with ``self.report`` once the job is over.

        The solvers' INFO and WARNING messages in order (ERROR lines are folded
        into the final error), then the success summary of each step or the
        job's error.
        """
        out = [(lv, t) for lv, t in self.messages if lv != "ERROR" and t]
        if self.state == SUCCEEDED:
            out += [("INFO", self.without_workdir(o.summary)) for o in self.outcomes if o.summary]
        elif self.state == FAILED:
            out.append(("ERROR", self.error))
        elif self.state == CANCELLED:
            out.append(("WARNING", self.error))
        return out


    def without_workdir(self, text):
        """``text`` without a trailing `` -> <file in the job's folder>`` (gone once applied)."""
        head, sep, path = text.rpartition(" -> ")
        if sep and self.workdir and os.path.abspath(path).startswith(os.path.abspath(self.workdir)):
            return head
        return text


# ---------------------------------------------------------------- the long-lived solver

class SolverServer:
    """``python -m solvers serve`` as a child process, read without blocking.

    Parameters
    ----------
    root, python, env : optional
        As for :class:`SolverJob`.

    The process sees the same environment as a job's (:func:`solver_environment`),
    runs in its own process group, and answers JSON lines (``solvers/serve.py``);
    a reader thread puts them on a queue that :meth:`events` drains.
    """

    def __init__(self, root=None, python=None, env=None):
        self.root = extension_root() if root is None else root
        self._python, self._env = python, env
        self._proc = None
        self._queue = queue.Queue()
        self._tail = []
        self._ids = itertools.count(1)
        self.ready = False
        self.started_at = 0.0

    @property
    def pid(self):
        """Process id of the server, or None."""
        return self._proc.pid if self._proc is not None else None

    def alive(self):
        """True while the server process runs."""
        return self._proc is not None and self._proc.poll() is None

    def start(self):
        """Start the process (if it is not running). Raises :class:`JobError`."""
        if self.alive():
            return self
        if not os.path.isdir(os.path.join(self.root, "solvers")):
            raise JobError(f"the solvers are missing from {self.root}: reinstall the VideoMocap "
                           "extension")
        python = self._python or python_executable()
        env = self._env if self._env is not None else solver_environment(self.root)
        kwargs = {"start_new_session": True} if os.name == "posix" else {
            "creationflags": getattr(subprocess, "CREATE_NO_WINDOW", 0)}
        try:
            self._proc = subprocess.Popen(
                [python, "-m", "solvers", "serve"], cwd=self.root, env=env, stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, encoding="utf-8",
                errors="replace", bufsize=1, **kwargs)
        except OSError as err:
            raise JobError(f"cannot start the solver process: {err}") from err
        self._queue = queue.Queue()
        self._tail = []
        self.ready = False
        self.started_at = time.monotonic()
        proc = self._proc
        threading.Thread(target=self._read_stdout, args=(proc, self._queue), daemon=True,
                         name="videomocap-serve-out").start()
        threading.Thread(target=self._read_stderr, args=(proc,), daemon=True,
                         name="videomocap-serve-err").start()
        return self

    def _read_stdout(self, proc, out):
        try:
            for line in proc.stdout:
                line = line.strip()
                if not line:
                    continue
                try:
                    event = json.loads(line)
                except ValueError:
                    self._tail = (self._tail + [line])[-_TAIL_LINES:]
                    continue
                if isinstance(event, dict):
                    out.put(event)
        except (OSError, ValueError):
            pass
        finally:
            out.put({"event": "exit"})

    def _read_stderr(self, proc):
        try:
            for line in proc.stderr:
                if line.strip():
                    self._tail = (self._tail + [line.rstrip()])[-_TAIL_LINES:]
        except (OSError, ValueError):
            pass

    def last_error_line(self):
        """The last line the server wrote on stderr ("" if none)."""
        return self._tail[-1].strip() if self._tail else ""

    def send(self, obj):
        """Write one request line; False when the server is gone."""
        if not self.alive():
            return False
        try:
            self._proc.stdin.write(json.dumps(obj, separators=(",", ":")) + "\n")
            self._proc.stdin.flush()
        except (OSError, ValueError):
            return False
        return True

    def new_id(self):
        """A request id not used before by this client."""
        return next(self._ids)

    def events(self):
        """Every answer line received since the last call (never blocks)."""
        out = []
        while True:
            try:
                event = self._queue.get_nowait()
            except queue.Empty:
                return out
            if event.get("event") == "ready":
                self.ready = True
            out.append(event)

    def kill(self):
        """Kill the process group now."""
        proc = self._proc
        if proc is None:
            return
        kill_process_group(proc)
        try:
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            pass
        for stream in (proc.stdin, proc.stdout, proc.stderr):
            try:
                stream.close()
            except (OSError, ValueError):
                pass
        self._proc = None

    def shutdown(self, timeout=2.0):
        """Ask the server to exit (after cancelling a running solve), kill it after ``timeout``."""
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            self.send({"op": "cancel"})
            self.send({"op": "shutdown"})
            try:
                proc.stdin.close()
            except (OSError, ValueError):
                pass
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                pass
        self.kill()


class ServerJob(SolverJob):
    """One re-solve request to the :class:`SolverServer`, with a :class:`SolverJob`'s interface.

    Parameters
    ----------
    request : dict
        The request (``op``, files, ``frames``...); its ``id`` is set on start.
    workdir : str
        Folder of the request's files (removed by :meth:`cleanup` unless ``keep``).
    output : str
        The result file the request writes.
    title, label : str
        For messages ("Re-solve Segment", "Re-solve frames 16..30").
    server : SolverServer, optional
        Default: the session's server (:func:`solver_server`), started if needed.
    """

    def __init__(self, request, workdir, output, title="Re-solve Segment", label="Re-solve",
                 server=None, keep=False):
        super().__init__([Step(label, [], output)], workdir, title=title, keep=keep)
        self.request = dict(request)
        self._server = server
        self.request_id = None
        self.seconds = None
        self.cpu_s = None

    def start(self):
        if self.state != PENDING:
            raise JobError(f"{self.title}: the job was already started")
        self.state = RUNNING
        self._index = 0
        self._started = time.monotonic()
        try:
            server = self._server or solver_server()
            server.start()
        except JobError as err:
            self._fail(f"{self.steps[0].label}: {err}")
            return self
        self._server = server
        server.events()  # drop what an earlier, abandoned request left behind
        self.request_id = server.new_id()
        self.request["id"] = self.request_id
        if not server.send(self.request):
            self._fail(f"{self.steps[0].label}: the solver process is not running"
                       + (f": {server.last_error_line()}" if server.last_error_line() else ""))
            return self
        _running.add(self)
        self.status = "starting the solver" if not server.ready else "solving"
        return self

    @property
    def pid(self):
        return self._server.pid if self._server is not None else None

    def is_process_alive(self):
        """True while the request runs in a live server."""
        return self.state == RUNNING and self._server is not None and self._server.alive()

    def poll(self):
        """Read the server's answers; return :attr:`finished`. Never blocks."""
        if self.state != RUNNING:
            return self.finished
        for event in self._server.events():
            kind = event.get("event")
            if kind == "exit":
                self._gone()
                return True
            if event.get("id") != self.request_id:
                continue
            if kind == "progress":
                try:
                    self.fraction = max(self.fraction, min(1.0, max(0.0, float(event.get("fraction", 0)))))
                except (TypeError, ValueError):
                    pass
                self.status = str(event.get("text") or self.status)
            elif kind == "message":
                level = event.get("level") if event.get("level") in LEVELS else "INFO"
                self.messages.append((level, str(event.get("text", ""))))
            elif kind == "done":
                self._done(event)
                return True
        if self._cancel_deadline is not None and time.monotonic() > self._cancel_deadline:
            # the server did not stop in time: kill it (the next re-solve starts a new one)
            self._server.kill()
            self._cancelled()
            return True
        return False

    def _done(self, event):
        _running.discard(self)
        code = int(event.get("exit", 1))
        self.returncode = code
        self.seconds, self.cpu_s = event.get("seconds"), event.get("cpu_s")
        seconds = time.monotonic() - self._started
        label = self.steps[0].label
        if self._cancel_deadline is not None or event.get("status") == "cancelled":
            self._cancelled(seconds)
            return
        output = self.steps[0].output
        if code == 0 and output and not os.path.isfile(output):
            code, event = 1, dict(event, error=f"the solver reported success but wrote no "
                                               f"{os.path.basename(output)}")
        if code != 0:
            why = event.get("error") or f"the solver answered status {code}"
            self.outcomes.append(Outcome(label, code, why, "", seconds))
            self._fail(f"{label} failed: {why}")
            return
        self.outcomes.append(Outcome(label, 0, "", str(event.get("summary") or ""), seconds))
        self.fraction = 1.0
        self.state = SUCCEEDED

    def _cancelled(self, seconds=None):
        _running.discard(self)
        if seconds is None:
            seconds = time.monotonic() - self._started
        self.outcomes.append(Outcome(self.steps[0].label, 1, "cancelled", "", seconds))
        self.state = CANCELLED
        self.error = f"{self.title}: cancelled by the user; nothing was changed"

    def _gone(self):
        _running.discard(self)
        if self._cancel_deadline is not None:
            self._cancelled()
            return
        last = self._server.last_error_line()
        self._server.kill()
        self._fail(f"{self.steps[0].label} failed: the solver process stopped"
                   + (f": {last}" if last else ""))

    def cancel(self, wait=False, grace_s=CANCEL_GRACE_S):
        """Ask the server to abort the solve; the job ends ``CANCELLED``, the server stays."""
        if self.state == PENDING:
            self.state = CANCELLED
            self.error = f"{self.title}: cancelled before it started"
            return
        if self.state != RUNNING:
            return
        if self._cancel_deadline is None:
            self._cancel_deadline = time.monotonic() + grace_s
            if not self._server.send({"op": "cancel"}):
                self._cancel_deadline = time.monotonic()
        if wait:
            while not self.poll():
                time.sleep(0.02)


_server = None


def solver_server():
    """The session's :class:`SolverServer` (created on first use, not started)."""
    global _server
    if _server is None:
        _server = SolverServer()
    return _server


def stop_solver_server():
    """Stop the session's solver server, if one runs (unregister, file load, quit)."""
    global _server
    server, _server = _server, None
    if server is not None:
        server.shutdown()


def new_workdir(prefix="videomocap-job-"):
    """A fresh temporary folder for a job's files."""
    return tempfile.mkdtemp(prefix=prefix)


def run_blocking(job, timeout=None, on_progress=None, poll_s=0.05):
    """Start ``job`` if needed and wait until it is over; return its state.

    Parameters
    ----------
    job : SolverJob
    timeout : float, optional
        Seconds after which the job is cancelled.
    on_progress : callable, optional
        ``on_progress(job)`` after every poll.
    """
    if job.state == PENDING:
        job.start()
    t0 = time.monotonic()
    while not job.poll():
        if on_progress is not None:
            on_progress(job)
        if timeout is not None and time.monotonic() - t0 > timeout:
            job.cancel(wait=True)
            job.error = f"{job.title}: stopped after {timeout:g} s"
            break
        time.sleep(poll_s)
    return job.state


# ---------------------------------------------------------------- the running job

_running = set()   # jobs with a live process (for the file-load and exit guards)
_active = None     # the job the UI shows (one at a time)
# The last UI job's ending, for the panel: {"title", "state", "text"} (memory only).
last_outcome = {}


def active_job():
    """The job started from the UI that has not been collected yet, or None."""
    return _active


def start_job(job):
    """Start ``job`` as the UI's job. Raises JobError when another one is running."""
    global _active
    if _active is not None and not _active.finished:
        raise JobError(f"'{_active.title}' is still running: wait for it or press Esc")
    _active = job
    try:
        job.start()
    except Exception:
        _active = None
        raise
    return job


def release_job(job):
    """Forget ``job`` as the UI's job (after its operator has applied or dropped it)."""
    global _active
    if _active is job:
        _active = None


def cancel_all(wait=True):
    """Cancel every job that still has a process (file load, quit, unregister)."""
    for job in list(_running):
        job.cancel(wait=wait, grace_s=1.0)
        job.cleanup()


atexit.register(stop_solver_server)
atexit.register(cancel_all)  # runs first: a running request is cancelled, then the server stops


def _on_load_pre(*_args):
    # A file being opened drops the modal operator that owned the job.
    global _active
    cancel_all()
    stop_solver_server()
    _active = None


def register():
    """Cancel running jobs when another file is opened."""
    import bpy
    bpy.app.handlers.persistent(_on_load_pre)  # stays across file loads, as it must
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister():
    """Remove the handler, stop any running job and the solver server."""
    import bpy
    if _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    cancel_all()
    stop_solver_server()
