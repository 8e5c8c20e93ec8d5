"""The supervisor: ``iaco-onboard``'s loop runs as a child OS process under it.

Why a separate process: a planner loop that dies (kill -9), hangs or is stopped (SIGSTOP)
cannot stop the rover itself, and the vehicle's own setpoint timeout may be long (ArduPilot
Rover's GUIDED timeout is a fixed 3 s, ``Rover/mode_guided.cpp``).  So the supervisor owns
the transport (the one MAVLink / CAN link, its signing state and sequence numbers) and
relays typed messages to the loop over a ``socketpair`` (SOCK_SEQPACKET: one pickled
message per packet).  When the loop falls silent for ``loop_timeout_s`` (it speaks at least
every PING_S while it runs) and its process is stopped (SIGSTOP: state T), or when it dies
(kill -9: at once), the supervisor streams zero setpoints, commands HOLD (STANDBY on an
AgileX base) and says so (STATUSTEXT, stderr, the events file).  A loop alive and running
but mute (a hang, or a machine too loaded to run it) gets the same after HANG_BOUNDS bounds,
and not before the time it declared for planning is over (:meth:`RelayLink.expect_silence`,
the global planning budget, plus one bound): a plan is not a hang.  A supervisor that was itself not
scheduled does not blame the loop for the gap.
Design reasoning: ``docs/design/ardupilot.md``.

Wire between supervisor and loop (both directions pickled tuples):
``("msg", Message)``, ``("ping",)``, ``("busy", seconds)``, ``("bye", exit_code)``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import pickle
import select
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_iface import (COMPANION_SENDS, CommandKind, Link, LinkError, ObstacleScan, Pose, Role, Severity,
                            StatusText, Velocity, VehicleCommand, VehicleMode, VehicleState, VelocitySetpoint,
                            backend_for)

log = logging.getLogger("iaco_onboard.supervisor")

#: The loop speaks at least this often while it runs (s, wall clock).
PING_S = 0.05
#: During a takeover: zero setpoints at this rate (Hz), HOLD re-sent this often (s) until seen.
ZERO_RATE_HZ = 20.0
HOLD_RETRY_S = 0.5
#: After the loop died: keep the rover stopped and measured this long, then exit (s).
DEAD_HOLD_S = 3.0
#: A loop alive and running (not stopped) but mute is taken over after this many bounds: a
#: hang, or a machine too loaded to run it (the sim's lockstep grace is 0.5 s; a shorter
#: takeover would only make a stalled HIL run stop-and-go).
HANG_BOUNDS = 3.0
#: A supervisor pass later than this (s) after the previous one was itself not scheduled.
SELF_STALL_S = 0.1
#: A rover slower than this (m/s) has stopped.
STOPPED_M_S = 0.01
MAX_PACKET = 1 << 20
#: The supervisor's first word to its loop child: inputs checked, link open, start.
GO = "go"
#: The loop child gives up waiting for GO after this long (s): opening a link can take a while.
GO_TIMEOUT_S = 120.0


def _pack(*item) -> bytes:
    return pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)


class RelayLink(Link):
    """The loop's end of the supervisor's socketpair: a :class:`Link` whose wire is the
    supervisor (who owns the real transport).  ``on_gone`` is called once when the
    supervisor is gone (EOF): the loop then stops."""

    def __init__(self, sock: socket.socket, url: str, on_gone=None):
        super().__init__(url, Role.COMPANION)
        self._sends = COMPANION_SENDS + (ObstacleScan,)
        self.sock = sock
        self.sock.setblocking(False)
        self.on_gone = on_gone
        self._last_ping = -math.inf
        self._gone = False

    def _put(self, *item) -> bool:
        try:
            self.sock.send(_pack(*item))
            return True
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            self._lost()
            return False

    def _lost(self) -> None:
        if not self._gone:
            self._gone = True
            log.warning("supervisor gone: stopping the loop")
            if self.on_gone is not None:
                self.on_gone()

    def ping(self) -> None:
        now = time.monotonic()
        if now - self._last_ping >= PING_S:
            self._last_ping = now
            self._put("ping")

    def expect_silence(self, seconds: float) -> None:
        """The loop is about to be busy for up to ``seconds`` (planning)."""
        self._put("busy", float(seconds))
        self._last_ping = time.monotonic()

    def bye(self, code: int) -> None:
        self._put("bye", int(code))

    def _send_internal(self, msg) -> bool:
        self.ping()
        return self._put("msg", msg) or None

    def _recv_internal(self, timeout_s):
        self.ping()
        if self._gone:
            time.sleep(min(timeout_s or 0.0, 0.05))
            return None
        try:
            ready, _, _ = select.select([self.sock], [], [], min(timeout_s if timeout_s is not None else PING_S, PING_S))
        except (OSError, ValueError):
            self._lost()
            return None
        if not ready:
            return None
        try:
            data = self.sock.recv(MAX_PACKET)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            data = b""
        if not data:
            self._lost()
            return None
        item = pickle.loads(data)
        return item[1] if item[0] == "msg" else None

    def _close_internal(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


@dataclass
class Takeover:
    """One episode of the supervisor stopping the rover."""

    reason: str
    wall_s: float                       # when it started (monotonic)
    silent_since_wall_s: float          # the loop's last word
    silent_since_stamp_us: int          # the vehicle clock then (newest pose stamp)
    start_xy: tuple[float, float] | None
    odometer_at_word_m: float = 0.0     # distance driven (vehicle poses) up to the loop's last word
    speed_at_word_m_s: float | None = None
    hold: bool = False                  # HOLD commanded (not only zeros)
    hold_seen: bool = False
    stop_time_s: float | None = None    # vehicle clock: loop's last word -> rover stopped
    stop_distance_m: float | None = None
    distance_m: float = 0.0
    last_xy: tuple[float, float] | None = None
    last_hold_wall: float = -math.inf

    def as_dict(self) -> dict:
        return {"cause": self.reason, "hold": self.hold, "hold_seen": self.hold_seen,
                "odometer_at_word_m": round(self.odometer_at_word_m, 4),
                "speed_at_word_m_s": None if self.speed_at_word_m_s is None else round(self.speed_at_word_m_s, 3),
                "silent_since_stamp_us": self.silent_since_stamp_us,
                "detect_s": round(self.wall_s - self.silent_since_wall_s, 3),
                "stop_time_s": None if self.stop_time_s is None else round(self.stop_time_s, 3),
                "stop_distance_m": None if self.stop_distance_m is None else round(self.stop_distance_m, 3)}


@dataclass
class Supervisor:
    """Relays between the real link and the loop child; takes over when the loop is silent."""

    link: Link
    sock: socket.socket
    proc: subprocess.Popen
    loop_timeout_s: float = 0.3
    events_path: Path | None = None
    hold_mode: VehicleMode = VehicleMode.HOLD
    takeovers: list = field(default_factory=list)

    def __post_init__(self) -> None:
        self.sock.setblocking(False)
        self.hello = False                 # the loop spoke once (before that, it is starting up)
        self.last_word = time.monotonic()
        self.busy_until = -math.inf
        self.stamp_us = 0                  # newest pose stamp (vehicle clock)
        self.xy: tuple[float, float] | None = None
        self.speed_m_s: float | None = None
        self.mode: VehicleMode | None = None
        self.active: Takeover | None = None
        self.bye_code: int | None = None
        self.dropped_to_loop = 0
        self._last_zero = -math.inf
        self._stop_signal: int | None = None
        self._last_judge = time.monotonic()
        self.odometer_m = 0.0              # distance driven by the vehicle's poses (m)
        self._at_word = (0, 0.0, None)     # (stamp us, odometer m, speed m/s) at the loop's last word

    # ---------------------------------------------------------------- say
    def _say(self, text: str, severity: Severity = Severity.WARNING, **fields) -> None:
        print(f"iaco-onboard supervisor: {text}", file=sys.stderr, flush=True)
        try:
            self.link.send(StatusText(self.stamp_us, severity, f"supervisor: {text}"[:StatusText.MAX_CHARS]))
        except LinkError:
            pass
        if self.events_path is not None:
            rec = {"kind": "supervisor", "t_s": round(self.stamp_us / 1e6, 3), "reason": text, **fields}
            try:
                with open(self.events_path, "a") as f:
                    f.write(json.dumps(rec) + "\n")
            except OSError:
                pass

    # ---------------------------------------------------------------- relay
    def _to_loop(self, msg) -> None:
        try:
            self.sock.send(_pack("msg", msg))
        except (BlockingIOError, InterruptedError):
            self.dropped_to_loop += 1      # a stopped loop's buffer is full: it gets fresh data later
        except OSError:
            pass

    def _watch(self, msg) -> None:
        if isinstance(msg, Pose):
            self.stamp_us = max(self.stamp_us, msg.stamp_us)
            t = self.active
            if t is not None and t.last_xy is not None:
                t.distance_m += math.dist(t.last_xy, (msg.x_m, msg.y_m))
            if t is not None:
                t.last_xy = (msg.x_m, msg.y_m)
            if self.xy is not None:
                self.odometer_m += math.dist(self.xy, (msg.x_m, msg.y_m))
            self.xy = (msg.x_m, msg.y_m)
        elif isinstance(msg, Velocity):
            self.speed_m_s = math.hypot(msg.vx_m_s, msg.vy_m_s)
            t = self.active
            if t is not None and t.stop_time_s is None and self.speed_m_s < STOPPED_M_S:
                t.stop_time_s = max(0.0, (msg.stamp_us - t.silent_since_stamp_us) / 1e6)
                t.stop_distance_m = self.odometer_m - t.odometer_at_word_m
                self._say(f"rover stopped {t.stop_time_s:.2f} s (vehicle clock) after the loop's last word, "
                          f"{t.stop_distance_m:.2f} m on", Severity.INFO, **t.as_dict())
        elif isinstance(msg, VehicleState):
            self.mode = msg.mode
            if self.active is not None and self.active.hold and msg.mode is self.hold_mode:
                self.active.hold_seen = True

    def pump(self, timeout_s: float = 0.005) -> None:
        """Move what is waiting both ways; judge the loop's health; act."""
        for _ in range(500):
            msg = self.link.recv(0.0)
            if msg is None:
                break
            self._watch(msg)
            self._to_loop(msg)
        try:
            ready, _, _ = select.select([self.sock], [], [], timeout_s)
        except (OSError, ValueError):
            ready = []
        if ready:
            for _ in range(500):
                try:
                    data = self.sock.recv(MAX_PACKET)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    data = b""
                if not data:
                    break                           # EOF: the loop is gone (its exit is seen below)
                self._from_loop(pickle.loads(data))
        self._judge(time.monotonic())

    def _from_loop(self, item: tuple) -> None:
        now = time.monotonic()
        self.last_word = now
        self._at_word = (self.stamp_us, self.odometer_m, self.speed_m_s)
        if not self.hello:
            self.hello = True
        if self.active is not None and self.proc.poll() is None:
            t = self.active
            self._say(f"loop responsive again after {now - t.silent_since_wall_s:.2f} s: handing back "
                      f"({'re-engage needed: HOLD was commanded' if t.hold else 'it drives on'})", Severity.INFO,
                      **t.as_dict())
            self.takeovers.append(t)
            self.active = None
        kind = item[0]
        if kind == "msg":
            try:
                self.link.send(item[1])
            except LinkError:
                pass
        elif kind == "busy":
            self.busy_until = now + float(item[1]) + self.loop_timeout_s
        elif kind == "bye":
            self.bye_code = int(item[1])

    # ---------------------------------------------------------------- judge, act
    def _judge(self, now: float) -> None:
        gap, self._last_judge = now - self._last_judge, now
        if gap > SELF_STALL_S:              # we were not scheduled: the loop may have spoken meanwhile
            self.last_word = max(self.last_word, now - SELF_STALL_S)
        if not self.hello or self.bye_code is not None:
            return
        dead = self.proc.poll() is not None
        silent = now - self.last_word
        stopped = not dead and silent > self.loop_timeout_s and _stopped(self.proc.pid)
        mute = silent > HANG_BOUNDS * self.loop_timeout_s and now > self.busy_until   # planning is not a hang
        if self.active is None and (dead or stopped or mute):
            why = (f"loop died ({_exit_text(self.proc.returncode)})" if dead else
                   f"loop silent for {silent:.2f} s (bound {self.loop_timeout_s:g} s), process stopped" if stopped else
                   f"loop running but mute for {silent:.2f} s (bound {HANG_BOUNDS * self.loop_timeout_s:.2f} s)")
            hold = dead or stopped or now > self.busy_until
            stamp, odo, speed = self._at_word
            self.active = Takeover(why, now, self.last_word, stamp, self.xy, odometer_at_word_m=odo,
                                   speed_at_word_m_s=speed, hold=hold, last_xy=self.xy)
            self._say(f"{why}: streaming zero setpoints" + (f" and commanding {self.hold_mode.value}" if hold else ""),
                      vehicle_stamp_us=self.stamp_us)
        t = self.active
        if t is None:
            return
        if not t.hold and (dead or stopped or now > self.busy_until):
            t.hold = True
            self._say(f"loop still silent ({silent:.2f} s): commanding {self.hold_mode.value}")
        if now - self._last_zero >= 1.0 / ZERO_RATE_HZ:
            self._last_zero = now
            try:
                self.link.send(VelocitySetpoint(self.stamp_us, 0.0, 0.0))
            except LinkError:
                pass
        if t.hold and not t.hold_seen and now - t.last_hold_wall >= HOLD_RETRY_S:
            t.last_hold_wall = now
            try:
                self.link.send(VehicleCommand(CommandKind.SET_MODE, mode=self.hold_mode))
            except LinkError:
                pass

    def request_stop(self, signum: int) -> None:
        """SIGTERM / SIGINT to the supervisor: passed on to the loop (it stops the rover)."""
        self._stop_signal = signum
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signum)
            except OSError:
                pass

    def run(self) -> int:
        """Relay until the loop exits; returns the exit code for ``iaco-onboard``."""
        stop_deadline = None
        while True:
            self.pump()
            if self._stop_signal is not None and stop_deadline is None:
                stop_deadline = time.monotonic() + 5.0
            if stop_deadline is not None and time.monotonic() > stop_deadline and self.proc.poll() is None:
                self.proc.kill()          # it would not stop: the takeover below stops the rover
            rc = self.proc.poll()
            if rc is None:
                continue
            self.pump(0.0)                # what it sent before it went
            if self.bye_code is not None:   # it ended its mission (and stopped the rover) itself
                return self.bye_code
            if self._stop_signal is not None and rc in (-self._stop_signal, 128 + self._stop_signal, 130):
                return 130                # stopped as asked (before its loop ran, or by the signal itself)
            if not self.hello:            # it never ran its loop: nothing was driven, its code says why
                return rc if rc >= 0 else 1
            # died without its goodbye: keep the rover stopped, measure, then go
            if self.active is None:
                self._judge(time.monotonic())
            if self.active is None:       # (defensive: _judge always starts one for a dead loop that ran)
                self.active = Takeover(f"loop died ({_exit_text(rc)})", time.monotonic(), self.last_word,
                                       self._at_word[0], self.xy, hold=True, last_xy=self.xy)
            until = time.monotonic() + DEAD_HOLD_S
            while time.monotonic() < until and not (self.active.stop_time_s is not None and self.active.hold_seen):
                self.pump()
            self.takeovers.append(self.active)
            self._say(f"exiting: the loop is gone ({_exit_text(rc)})", **self.active.as_dict())
            time.sleep(0.05)              # let the last datagrams leave
            return 1


def _exit_text(rc: int | None) -> str:
    if rc is None:
        return "running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit {rc}"


def _stopped(pid: int) -> bool:
    """Linux: the process is stopped (SIGSTOP / a debugger): state T or t in /proc/PID/stat."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except (OSError, IndexError):
        return False


def hold_mode_for(url: str) -> VehicleMode:
    """What "stop and stay stopped" is for the vehicle behind ``url``: ArduPilot's HOLD, or
    STANDBY (CAN command mode off) on an AgileX base."""
    return VehicleMode.STANDBY if backend_for(url) == "can" else VehicleMode.HOLD


def spawn_loop(argv: list[str]) -> tuple[subprocess.Popen, socket.socket]:
    """Start ``iaco-onboard``'s loop as a child (the same arguments plus ``--loop-fd``)."""
    parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    for s in (parent, child):
        for opt in (socket.SO_SNDBUF, socket.SO_RCVBUF):
            try:
                s.setsockopt(socket.SOL_SOCKET, opt, 4 * 1024 * 1024)
            except OSError:
                pass
    cmd = [sys.executable, "-m", "iaco_onboard.cli", *argv, "--loop-fd", str(child.fileno())]
    proc = subprocess.Popen(cmd, pass_fds=(child.fileno(),), env={**os.environ, "PYTHONUNBUFFERED": "1"})
    child.close()
    return proc, parent


def wait_for_go(fd: int, timeout_s: float = GO_TIMEOUT_S) -> bool:
    """The loop child: block until the supervisor has checked the inputs and opened the
    link (True), or is gone / silent for ``timeout_s`` (False)."""
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return False
    try:
        data = os.read(fd, MAX_PACKET)
    except OSError:
        return False
    return bool(data) and pickle.loads(data) == (GO,)


def die_with_parent() -> None:
    """Linux: SIGTERM this process when its parent (the supervisor) dies."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)           # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_supervised(args, argv: list[str]) -> int:
    """``iaco-onboard`` as a supervisor: check every input, open the link, start the loop
    child (the same arguments) and relay until it exits.  Bad input exits 2 before anything
    starts; a link that cannot be opened exits 4."""
    from .exitcodes import ExitCode

    # the loop child starts first (its interpreter, imports and compiled planner load while
    # this process loads its own and checks the inputs); it waits for GO and is killed
    # unheard on bad input
    try:
        proc, sock = spawn_loop(argv)
    except OSError as exc:
        print(f"iaco-onboard: cannot start the planner loop: {exc}", file=sys.stderr)
        return int(ExitCode.ABORTED)
    from .cli import ConfigError, _LinkFailure, _prepare, open_companion_link
    from .maps import MapFormatError

    def kill_loop() -> None:
        proc.kill()
        proc.wait()
        sock.close()

    try:
        prep = _prepare(args)
        link = open_companion_link(args, prep)
    except (ConfigError, MapFormatError, ValueError) as exc:
        kill_loop()
        print(f"iaco-onboard: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except _LinkFailure as exc:
        kill_loop()
        print(f"iaco-onboard: {exc}", file=sys.stderr)
        return int(ExitCode.LINK)
    except BaseException:
        kill_loop()
        raise
    try:
        sock.send(_pack(GO))
    except OSError as exc:      # the child died at start (its stderr says why)
        kill_loop()
        link.close()
        print(f"iaco-onboard: the planner loop did not start: {exc}", file=sys.stderr)
        return int(ExitCode.ABORTED)
    sup = Supervisor(link, sock, proc, loop_timeout_s=prep["config"].link.loop_timeout_s,
                     events_path=args.events, hold_mode=hold_mode_for(args.link))
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda n, _f: sup.request_stop(n))
    log.info("supervising the loop (pid %d): zero setpoints and %s after %.2f s of silence",
             proc.pid, sup.hold_mode.value, sup.loop_timeout_s)
    try:
        return sup.run()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        link.close()
        sock.close()
