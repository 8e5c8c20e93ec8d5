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
"""

from __future__ import annotations

import fcntl
import os
import pickle
import signal
import subprocess
import sys
from pathlib import Path

PIPE_SIZE = 1 << 20     # bytes: a second of logged rows fits (Linux's default pipe-max-size)
WRITE_CHUNK = 1 << 16   # bytes per os.write of what is pending
CLOSE_TIMEOUT_S = 60.0  # the child's time to write out what is left at close
NICE = 10               # the child's niceness: the planner and the sim come first
WRITER = (sys.executable, "-m", "iaco_onboard.rerun_writer")


class RerunStream:
    """A rerun ``RecordingStream`` (``app_id``) saved to ``path`` and/or streamed to ``url``,
    in a child process.  ``writer`` is the child's command (the default runs this module
    with this interpreter; tests pass one that starts late)."""

    def __init__(self, app_id: str, path: "str | Path | None", url: str | None = None,
                 writer: "tuple[str, ...] | list[str]" = WRITER):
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

    @property
    def pending_bytes(self) -> int:
        """Bytes of calls not yet taken by the child (kept here until it reads)."""
        return len(self._pending)

    def call(self, fn, *args) -> None:
        """Have the child run ``fn(rr, rec, *args)``; ``fn`` must be a module-level function
        and ``args`` picklable (and not changed afterwards: they are pickled now)."""
        self._pending += pickle.dumps((fn, args), protocol=pickle.HIGHEST_PROTOCOL)
        self._pump()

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
        (raises if it failed: the recording would be incomplete)."""
        os.set_blocking(self._fd, True)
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
