"""A rerun recording written by a child process (shell: the parent never imports rerun).

``import rerun`` costs ~0.45 s of CPU and turning rows into Arrow batches another ~0.3 s a
paper-scenario run, per process; in the HIL lockstep both were on the critical path (the
planner's import before it opens its link, its conversions while the sim waits for its
setpoints; likewise the sim's).  :class:`RerunStream` hands each call to a child process
instead (``python -m iaco_onboard.rerun_writer``, niced, so that it runs on the CPU the
lockstep leaves idle) that imports rerun and writes the ``.rrd``.

Each call is a module-level function and its arguments, ``fn(rr, rec, *args)``, pickled
down a pipe; the child runs them in order on one thread (rerun's time cursor is per
thread, so a ``set_time`` holds for the calls after it).  The pipe is non-blocking: what
the child has not read yet is kept in the parent, so a call never waits for the child
(while it still imports rerun, say) and :meth:`RerunStream.close` sends the rest and waits
until the file is complete.

What is kept is bounded (``max_pending_bytes``, default :data:`MAX_PENDING_BYTES`): a child
that cannot keep up (a busy machine, a long field run) would otherwise grow the planner's
memory without end.  A call that would take the kept bytes past the cap is dropped whole
(the newest call, never one already kept: so never one partly in the pipe, and the pipe
stays a sequence of whole pickles), and counted (:attr:`RerunStream.dropped_calls`,
:attr:`RerunStream.dropped_bytes`).  Dropping the newest is the simple choice: what was
kept goes out in order and unchanged (the recorders' calls each set their own time), so
the file is the run with gaps where the child was behind, and state that is re-logged (a
trail) comes back at its next call; dropping the oldest instead would keep the latest
state for a live viewer but needs the calls kept apart.  At close a dropped count is
logged as a warning here and, as the recording's last entry, as a ``WARN`` TextLog on
``recording/dropped`` (exempt from the cap), so that a replay shows that rows are missing.
"""

from __future__ import annotations

import fcntl
import logging
import os
import pickle
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

PIPE_SIZE = 1 << 20     # bytes: a second of logged rows fits (Linux's default pipe-max-size)
WRITE_CHUNK = 1 << 16   # bytes per os.write of what is pending
CLOSE_TIMEOUT_S = 60.0  # the child's time to write out what is left at close
NICE = 10               # the child's niceness: the planner and the sim come first
MAX_PENDING_BYTES = 64 << 20   # calls kept here for a child that is behind (a paper run logs ~20 kB/s)
DROPPED_ENTITY = "recording/dropped"   # the TextLog at close that says how much was dropped
WRITER = (sys.executable, "-m", "iaco_onboard.rerun_writer")

log = logging.getLogger(__name__)


class TrailSegments:
    """A path driven, kept for logging as segments of ``segment_s`` of stream time: a replay
    re-log sends only the open segment (at most a segment's points), not the whole run,
    which grew a long run's recording (and the recorder's CPU) with the square of its
    length.  A viewer shows every segment's latest strip, so the whole trail at any time;
    each segment starts where the previous one ends.  Pure Python (no rerun)."""

    def __init__(self, segment_s: float):
        if not segment_s > 0:
            raise ValueError(f"segment_s must be > 0, got {segment_s}")
        self.segment_s = float(segment_s)
        self.k = 0                                  # the open segment's number
        self.points: list[tuple[float, float]] = []
        self.start_s: float | None = None           # when the open segment was opened
        self.unsent = False                         # it has points not taken yet

    def add(self, t_s: float, x_m: float, y_m: float) -> None:
        self.points.append((float(x_m), float(y_m)))
        self.unsent = True
        if self.start_s is None:
            self.start_s = float(t_s)

    def take(self, t_s: float) -> "tuple[int, list[tuple[float, float]]] | None":
        """(segment number, its points) to log at ``t_s``, or None when nothing is new; a
        segment that spans ``segment_s`` by then is closed and the next one opened."""
        if not self.unsent:
            return None
        out = (self.k, list(self.points))
        self.unsent = False
        if self.start_s is not None and t_s - self.start_s >= self.segment_s - 1e-6:
            self.k += 1
            self.points = self.points[-1:]
            self.start_s = float(t_s)
        return out


class RerunStream:
    """A rerun ``RecordingStream`` (``app_id``) saved to ``path`` and/or streamed to ``url``,
    in a child process.  ``writer`` is the child's command (the default runs this module
    with this interpreter; tests pass one that starts late).  At most ``max_pending_bytes``
    of calls the child has not taken yet are kept here; a call that does not fit is dropped
    (the newest: see the module's docstring) and counted in :attr:`dropped_calls` and
    :attr:`dropped_bytes`."""

    def __init__(self, app_id: str, path: "str | Path | None", url: str | None = None,
                 writer: "tuple[str, ...] | list[str]" = WRITER, max_pending_bytes: int = MAX_PENDING_BYTES):
        if path is None and not url:
            raise ValueError("a rerun recording needs a path or a url")
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
        root = str(Path(__file__).resolve().parent.parent)   # the child imports the same checkout
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))
        self._proc = subprocess.Popen([*writer, app_id, "" if path is None else str(path), url or ""],
                                      stdin=subprocess.PIPE, env=env)
        self._fd = self._proc.stdin.fileno()
        try:
            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_SIZE)
        except OSError:
            pass   # a smaller pipe only means more is kept here until the child reads it
        os.set_blocking(self._fd, False)
        self._pending = bytearray()
        self._max_pending = int(max_pending_bytes)
        self._dropped: Counter[str] = Counter()   # function name -> calls dropped
        self._dropped_bytes = 0
        self._target = " and ".join(str(x) for x in (path, url) if x)

    @property
    def pending_bytes(self) -> int:
        """Bytes of calls not yet taken by the child (kept here until it reads)."""
        return len(self._pending)

    @property
    def dropped_calls(self) -> int:
        """Calls dropped because the child was too far behind (``max_pending_bytes``)."""
        return sum(self._dropped.values())

    @property
    def dropped_bytes(self) -> int:
        """Pickled bytes of the dropped calls."""
        return self._dropped_bytes

    def call(self, fn, *args) -> None:
        """Have the child run ``fn(rr, rec, *args)``; ``fn`` must be a module-level function
        and ``args`` picklable (and not changed afterwards: they are pickled now).  Dropped
        (and counted) if it would take what is kept for the child past the cap."""
        data = pickle.dumps((fn, args), protocol=pickle.HIGHEST_PROTOCOL)
        if len(self._pending) + len(data) > self._max_pending:
            self._pump()            # the child may have read since the last call
            if len(self._pending) + len(data) > self._max_pending:
                self._dropped[getattr(fn, "__name__", repr(fn))] += 1
                self._dropped_bytes += len(data)
                return
        self._pending += data
        self._pump()

    def _dropped_text(self) -> str:
        kinds = ", ".join(f"{name} {n}" for name, n in self._dropped.most_common())
        return (f"{self.dropped_calls} logging calls ({self._dropped_bytes} bytes) dropped: the rerun writer "
                f"fell behind, rows are missing from this recording ({kinds})")

    def _pump(self) -> None:
        while self._pending:
            try:
                with memoryview(self._pending) as view, view[:WRITE_CHUNK] as chunk:
                    n = os.write(self._fd, chunk)
            except BlockingIOError:
                return
            except BrokenPipeError:    # the child is gone: close() reports it
                self._pending.clear()
                return
            del self._pending[:n]

    def close(self) -> None:
        """Send what is pending, let the child flush and close the file, and wait for it
        (raises if it failed: the recording would be incomplete).  Calls dropped on the way
        are reported: a warning logged here and a last ``WARN`` TextLog entry in the
        recording (:data:`DROPPED_ENTITY`)."""
        os.set_blocking(self._fd, True)
        if self._dropped:
            text = self._dropped_text()
            log.warning("%s: %s", self._target, text)
            self._pending += pickle.dumps((_log_dropped, (text,)), protocol=pickle.HIGHEST_PROTOCOL)  # past the cap
        self._pump()
        try:
            self._proc.stdin.close()
        except BrokenPipeError:
            pass   # the child is gone: its exit code says why
        try:
            code = self._proc.wait(timeout=CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            code = self._proc.wait()
        if code != 0:
            raise RuntimeError(f"rerun writer exited with {code}: the recording may be incomplete")


def _log_dropped(rr, rec, text: str) -> None:
    """The child's last entry when calls were dropped (at the time last set)."""
    rec.log(DROPPED_ENTITY, rr.TextLog(text, level="WARN"))


def main(argv: list[str] | None = None) -> int:
    """The child: ``APP_ID PATH URL`` (either may be empty), calls on stdin until EOF."""
    app_id, path, url = argv if argv is not None else sys.argv[1:]
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # a Ctrl-C ends the parent, which then closes us
    os.nice(NICE)
    import rerun as rr

    rec = rr.RecordingStream(app_id)
    sinks = [rr.FileSink(path)] if path else []
    if url:
        sinks.append(rr.GrpcSink(url))
    rec.set_sinks(*sinks)
    inp = sys.stdin.buffer
    while True:
        try:
            fn, args = pickle.load(inp)
        except (EOFError, pickle.UnpicklingError):   # closed (or the parent died mid-call)
            break
        fn(rr, rec, *args)
    rec.flush()
    rec.disconnect()    # the file is complete and closed here
    return 0


if __name__ == "__main__":
    code = main()
    # skip the interpreter's teardown with rerun loaded (0.1-0.15 s, while the parent waits)
    sys.stderr.flush()
    os._exit(code)
