"""The world process: ground truth, the lockstep barrier (or the wall clock), recording.

Tick k (DESIGN.md "Time"): publish every robot's tick-k readings, each with the
broadcast of its in-neighbour relayed from that robot's tick-(k-1) report; record tick
k-1 while the robots compute; read reports until every robot's tick-k one is in (the
barrier); integrate [t_k, t_k+1) with the core's kinematics. A robot that misses the
barrier for ``emulator.barrier_timeout_s`` wall seconds, or whose process dies
(liveliness), is logged and handled by ``emulator.on_timeout``: ``abort`` ends the run
with an error naming it; ``hold`` keeps it at rest (v = omega = 0, telemetry NaN) and goes on, its
out-neighbours told through the ``held`` flag of their readings; a held robot whose
liveliness token reappears is waited for again from the next tick.

Realtime (``emulator.mode = "realtime"``): tick k starts at k * dt / speed wall seconds
after the first; the world publishes the readings, then serves the robots' reports
until the next tick starts (the latest one of each robot is the broadcast the next
readings relay); each passes its robot's command channel (swarm.links, a
wall-clock delay through a TimerQueue served by this loop), and the world integrates
with the freshest command delivered by then, holding the last one when none came.
Faults are named as in lockstep (a robot silent for barrier_timeout_s included); a
held robot stays held in realtime: rejoining is lockstep only.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from agents.controller import Output
from swarm import messages as m
from swarm.config import Config
from swarm.engine import RunResult, link_counters
from swarm.errors import RunError
from swarm.links import COMMAND, Channel, ChannelStats, CommandLinks, LinkEvents, TimerQueue
from swarm.metrics import rms
from swarm.recorder import Recorder
from swarm.transport import Counters, Keys, Node, decoding
from swarm.world_model import WorldModel

NAN = float("nan")


HELD = Output(0.0, 0.0, *[NAN] * 9)  # what a held robot "reports": at rest, no telemetry
_SILENT = (0.0, 0.0, 0.0, 0.0, 0)  # the broadcast relayed for a robot not heard from


class _Stopped(Exception):
    """Raised inside the loop when stop() turns true."""


class World:
    """Runs the lockstep loop of one run over an open zenoh ``node``."""

    def __init__(self, config: Config, node: Node, keys: Keys, recorder: Recorder | None):
        self.config, self.node, self.keys, self.recorder = config, node, keys, recorder
        self.model = WorldModel(config)
        self.ids = config.ids
        self.n = len(self.ids)
        self.index = {rid: k for k, rid in enumerate(self.ids)}
        self._spans = self.model.spans
        self._src_index = self.model.src.tolist()
        self._src_ids = [m.REFERENCE if s == self.n else self.ids[s] for s in self._src_index]
        self._leader = self.index[config.leader_id]
        self._sensor_pub = [node.publisher(keys.sensor(rid)) for rid in self.ids]
        self.counters = Counters()
        self.late_commands = 0
        self.faults: list[str] = []
        self.held: set[int] = set()  # robot indices held at rest
        self._rejoining: set[int] = set()  # back this tick: waited for, still "held" to others
        self._exits_seen: set[int] = set()  # robots whose process exit was handled
        self._robot_drops = [0] * self.n
        impaired = not config.links.identity
        self.command_links = CommandLinks(config) if impaired else None
        self.link_events = LinkEvents(config) if impaired else None
        self._links: list[tuple] = [()] * self.n  # each robot's last link states
        self.realtime = config.emulator.mode == "realtime"
        if self.realtime:
            self.period_s = config.run.dt_s / config.emulator.speed
            self.late_ticks = 0  # ticks that started over half a period late
            self._reports: queue.SimpleQueue = queue.SimpleQueue()  # (mono, wall_ns, Report)
            self._timers = TimerQueue()
            self._cmd_channels = [Channel(config.links.command, config.run.seed, COMMAND, rid,
                                          -2) for rid in self.ids]
            self._cmd_stats = [ChannelStats() for _ in self.ids]
            self._cmd: list[tuple | None] = [None] * self.n  # (tick, v, omega, latency_ms)
            self._taken = [-1] * self.n  # tick of each robot's newest report taken
            self.link_events = LinkEvents(config)
        # barrier state, guarded by _lock (the liveliness callback runs on zenoh's thread)
        self._lock = threading.Lock()
        self._tick = -1
        self._got = [False] * self.n
        self._count = 0
        self._out: list[Output] = [HELD] * self.n  # this tick's reports
        # each robot's broadcast, relayed in its out-neighbours' readings: (v, omega,
        # ref_v, ref_omega, sent_ns) of its latest report taken (zero before the first)
        self._board: list[tuple] = [_SILENT] * self.n
        self._gone: set[int] = set()  # liveliness lost, not yet handled
        self._back: set[int] = set()  # liveliness regained while held
        self._recent = [(-1, -1)] * self.n  # ticks of each robot's last two reports
        in_edges = {rid: len(config.in_edges(rid)) for rid in self.ids}
        self._take = decoding(
            self._on_report, self.counters, senders=set(self.ids), kinds=(m.Report,),
            accept=lambda r: len(r.links) in (0, in_edges[r.sender]))
        if self.realtime:  # reports are served by the realtime loop, with timeouts
            node.subscribe(keys.all_reports(), self._take)
        else:  # the barrier reads them itself (woken every 50 ms to check on faults)
            self._inbox = node.inbox(keys.all_reports(), wake_s=0.05)
        node.watch_alive(keys.all_robots_alive(), self._on_alive, history=False)

    # --------------------------------------------------------------- reports, liveliness
    def _on_report(self, cmd: m.Report) -> None:
        """A decoded report: lockstep, from the barrier's loop; realtime, on zenoh's
        thread (queued for the main loop, which passes it through the command channel)."""
        if self.realtime:
            self._reports.put((time.monotonic(), time.time_ns(), cmd))
            return
        i = self.index[cmd.sender]
        with self._lock:
            self._recent[i] = (self._recent[i][1], cmd.tick)
            if cmd.tick != self._tick or self._got[i]:
                self.late_commands += 1
                return
            self._got[i] = True
            self._count += 1
        self._keep(i, cmd)

    def _keep(self, i: int, cmd: m.Report) -> None:
        """Robot i's report as the one the world records and relays (both modes)."""
        self._out[i] = Output(cmd.v, cmd.omega, cmd.ref_v, cmd.ref_omega, cmd.rho, cmd.phi,
                              cmd.alpha, cmd.theta_err, cmd.z, cmd.v_bar, cmd.omega_bar)
        self._robot_drops[i] = cmd.dropped
        self._links[i] = cmd.links
        self._board[i] = (cmd.v, cmd.omega, cmd.ref_v, cmd.ref_omega, cmd.stamp_ns)

    def _on_alive(self, key: str, alive: bool) -> None:
        try:
            i = self.index[int(key.rsplit("/", 1)[1])]
        except (KeyError, ValueError):
            return
        with self._lock:
            (self._back if alive else self._gone).add(i)
        if not alive and not self.realtime:
            self._inbox.wake()  # the barrier handles it now

    # --------------------------------------------------------------- the loop
    def run(self, *, barrier_timeout_s: float, policy: str,
            exited: Callable[[], dict[int, int]] | None = None,
            progress: Callable[[int, int], None] | None = None,
            stop: Callable[[], bool] | None = None, keep_poses: bool = False) -> RunResult:
        """Run every tick; return the result.

        exited(): robot id -> exit code of robot processes that have ended (launcher).
        stop(): true once the run must end (Ctrl-C, SIGTERM), checked before each tick and
        while waiting at the barrier; the result is then ``interrupted``. A robot failing
        under policy ``abort`` ends the run early with ``error`` set.
        """
        self._stop = stop or (lambda: False)
        model, ticks = self.model, self.config.run.ticks
        t = np.arange(ticks) * self.config.run.dt_s
        rms_series = np.zeros(ticks)
        poses = np.zeros((ticks, self.n, 3)) if keep_poses else None
        pending = None  # tick k-1's record, written while the robots compute tick k
        interrupted = False
        error = None
        k = 0
        try:
            for k in range(ticks):
                if self._stop():
                    raise _Stopped
                if self.realtime:
                    self._start_tick(k)
                else:
                    self._open_barrier(k)
                self._publish_sensors(k)
                if pending is not None:
                    record, pending = pending, None  # never written twice if interrupted
                    self._record(*record)
                if self.realtime:
                    outs, applied = self._serve_tick(k, barrier_timeout_s, policy, exited)
                else:
                    self._wait_barrier(k, barrier_timeout_s, policy, exited)
                    outs, applied = list(self._out), None
                    if self.command_links is not None:
                        applied = self.command_links.apply(k, [(o.v, o.omega) for o in outs])
                        for i in self.held:
                            applied[i] = (0.0, 0.0)
                links = None if applied is None else [
                    () if i in self.held else s for i, s in enumerate(self._links)]
                refs = model.references()
                errors = model.formation_errors(refs)
                rms_series[k] = rms(errors)
                if poses is not None:
                    poses[k] = model.poses[: self.n]
                # counters as of this tick's barrier: the same in every run of a config
                stats = self.summary_counters() if k % 100 == 0 else None
                pending = (k, model.poses, refs, outs, errors, rms_series[k], stats, applied,
                           links)
                moves = outs if applied is None else applied
                model.advance([o[0] for o in moves], [o[1] for o in moves])
                if progress is not None and k % 100 == 0:
                    progress(k, ticks)
            k = ticks
        except _Stopped:
            interrupted = True
        except RunError as exc:
            error = str(exc)
        finally:
            if pending is not None:
                self._record(*pending)
            self.stop_robots(k)
        if self.realtime and self.late_ticks > 0.1 * k:
            self._event(max(k - 1, 0), "warning", (
                f"realtime: {self.late_ticks} of {k} ticks started over half a period late; "
                f"this machine cannot keep up with speed {self.config.emulator.speed:g}"))
        result = RunResult(t=t[:k], dt_s=self.config.run.dt_s, rms=rms_series[:k],
                           final_poses=model.poses[: self.n].copy(),
                           threshold=self.config.record.settle_threshold,
                           poses=None if poses is None else poses[:k],
                           interrupted=interrupted, counters=self.summary_counters(),
                           error=error)
        if self.recorder is not None:
            self.recorder.stats(max(k - 1, 0), result.counters)
        return result

    def stop_robots(self, k: int) -> None:
        """Tell every robot to leave (safe to call more than once)."""
        stop = m.encode(m.Control(k, m.STOP))
        for pub in self._sensor_pub:
            pub.put(stop)

    def summary_counters(self) -> dict:
        c = self.counters.snapshot()
        links = {}
        if self.realtime:
            links = link_counters(self._links, self._cmd_stats)
            links["late_ticks"] = self.late_ticks
        elif self.command_links is not None:
            links = link_counters(self._links, self.command_links.stats)
        return {
            **links,
            "commands_received": c["decoded"],
            "commands_dropped": self.counters.dropped,
            "commands_late": self.late_commands,
            "robot_dropped": int(sum(self._robot_drops)),
            "faults": len(self.faults),
            "held_robots": sorted(self.ids[i] for i in self.held),
        }

    # --------------------------------------------------------------- realtime
    def _start_tick(self, k: int) -> None:
        """Tick k starts k periods after tick 0 (late ones are counted, not skipped)."""
        now = time.monotonic()
        if k == 0:
            self._t0 = now
            self._heard = [now] * self.n  # when each robot's last report came
        elif now > self._t0 + (k + 0.5) * self.period_s:
            self.late_ticks += 1
        with self._lock:
            self._tick = k

    def _serve_tick(self, k: int, timeout_s: float, policy: str, exited) -> tuple[list, list]:
        """Serve reports and due commands until tick k+1 starts; return what the world
        records (the latest report of each robot) and applies (its latest command). A
        robot silent for ``timeout_s`` wall seconds is a fault, as one missing the
        lockstep barrier is."""
        deadline = self._t0 + (k + 1) * self.period_s
        while True:
            now = time.monotonic()
            for item in self._timers.pop_due(now):
                self._deliver_command(*item, time.time_ns())
            if now >= deadline:
                break
            due = self._timers.next_due()
            wait = min(deadline, due if due is not None else deadline) - now
            try:
                mono, wall, cmd = self._reports.get(timeout=max(wait, 0.0))
            except queue.Empty:
                continue
            self._take_report(mono, wall, cmd)
        if self._stop():
            raise _Stopped
        with self._lock:
            gone, self._gone = self._gone, set()
        self._process_faults(k, gone, policy, exited)
        now = time.monotonic()
        for i, heard in enumerate(self._heard):
            if i not in self.held and now - heard > timeout_s:
                self._fault(k, i, f"sent nothing for {timeout_s:g} s", policy)
        outs = [HELD if i in self.held else o for i, o in enumerate(self._out)]
        applied = [(0.0, 0.0, NAN) if i in self.held or c is None else c[1:]
                   for i, c in enumerate(self._cmd)]
        return outs, applied

    def _take_report(self, mono: float, wall_ns: int, cmd: m.Report) -> None:
        i = self.index[cmd.sender]
        if cmd.tick > self._tick or cmd.tick <= self._taken[i]:  # from the future, or a
            self.late_commands += 1  # replay or a reordered old one: not newer than known
            return
        self._taken[i] = cmd.tick
        self._keep(i, cmd)
        self._heard[i] = mono
        st = self._cmd_stats[i]
        st.sent += 1
        delays = self._cmd_channels[i].fate(cmd.tick)
        if not delays:
            st.lost += 1
        for n, d in enumerate(delays):
            item = (i, cmd.tick, cmd.v, cmd.omega, cmd.stamp_ns, n == 0)
            if d == 0.0:
                self._deliver_command(*item, wall_ns)
            else:
                self._timers.push(mono + d / self.config.emulator.speed, item)

    def _deliver_command(self, i: int, tick: int, v: float, omega: float, stamp_ns: int,
                         first: bool, wall_ns: int) -> None:
        st = self._cmd_stats[i]
        st.delivered += first
        st.duplicates += not first
        held = self._cmd[i]
        if held is None or held[0] < tick:
            latency_ms = (wall_ns - stamp_ns) / 1e6 * self.config.emulator.speed  # simulated
            self._cmd[i] = (tick, v, omega, latency_ms)

    # --------------------------------------------------------------- helpers
    def _open_barrier(self, k: int) -> None:
        with self._lock:
            # A process that is back is waited for once it has reported ticks k-2 and k-1
            # in a row: then it keeps up with the sensor messages of the live run, not
            # with a backlog (a resumed process) or a start-up.
            self._back &= self.held
            self._rejoining = {i for i in self._back if self._recent[i] == (k - 2, k - 1)}
            self._back -= self._rejoining
            for i in self._rejoining:
                # waited for from this tick; its followers keep "held" for one more tick,
                # since the world did not take its tick-(k-1) report
                self.held.discard(i)
                self._event(k, "info", f"robot {self.ids[i]} is back; waiting for it again")
            self._tick = k
            self._got = [False] * self.n
            self._count = 0
            for i in self.held:
                self._hold_slot(i)

    def _hold_slot(self, i: int) -> None:
        self._got[i] = True
        self._count += 1
        self._out[i] = HELD

    def _publish_sensors(self, k: int) -> None:
        model = self.model
        v_d, w_d = model.reference_velocity()
        heading, rel, rel_heading = model.sense()
        rx, ry, rh = rel.real.tolist(), rel.imag.tolist(), rel_heading.tolist()
        heading = heading.tolist()
        held = self.held | self._rejoining
        stamp = time.time_ns() if self.realtime else 0  # lockstep logs stay deterministic
        # per source index, what its readings relay; row n: the reference
        rows = [_SILENT if j in held else b for j, b in enumerate(self._board)]
        rows.append((v_d, w_d, v_d, w_d, stamp))
        src = self._src_index
        for i, (start, end) in enumerate(self._spans):
            readings = tuple(
                m.Reading(self._src_ids[e], rx[e], ry[e], rh[e], src[e] in held, *rows[src[e]])
                for e in range(start, end))
            leader = i == self._leader
            msg = m.Sensor(k, self.ids[i], heading[i], v_d if leader else NAN,
                           w_d if leader else NAN, readings, stamp)
            self._sensor_pub[i].put(m.encode(msg))

    def _wait_barrier(self, k, timeout_s, policy, exited) -> None:
        """Read reports until every robot's tick-k report is in (or it is held); on each
        wake of the inbox (every 50 ms, or a liveliness change) check for a stop, for
        faults and for the barrier timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                gone, self._gone = self._gone, set()
                if self._count == self.n and not gone:
                    return
            if not gone:
                data = self._inbox.get()
                if data is not None:
                    self._take(data)
                    continue
            if self._stop():
                raise _Stopped
            self._process_faults(k, gone, policy, exited)
            if time.monotonic() > deadline:
                with self._lock:
                    missing = [i for i in range(self.n) if not self._got[i]]
                for i in missing:
                    self._fault(k, i, f"missed the barrier for {timeout_s:g} s", policy)

    def _process_faults(self, k: int, gone: set[int], policy: str, exited) -> None:
        """Fault robots whose liveliness token went (``gone``) or whose process exited."""
        for i in sorted(gone):
            if i not in self.held:
                self._fault(k, i, "lost its liveliness token (process gone)", policy)
        for rid, code in sorted((exited() if exited else {}).items()):
            i = self.index[rid]
            if i not in self._exits_seen:  # an old process's code, once only
                self._exits_seen.add(i)
                if i not in self.held:
                    self._fault(k, i, f"process exited with code {code}", policy)

    def _fault(self, k: int, i: int, reason: str, policy: str) -> None:
        message = f"robot {self.ids[i]} {reason} at tick {k} (t = {k * self.config.run.dt_s:g} s)"
        self.faults.append(message)
        if policy == "abort":
            self._event(k, "error", message + "; aborting")
            raise RunError(message)
        self._event(k, "warning", message + "; holding it at rest")
        with self._lock:
            self.held.add(i)
            if not self._got[i]:
                self._hold_slot(i)

    def _event(self, k: int, level: str, message: str) -> None:
        if self.recorder is not None:
            self.recorder.event(k, level, message)

    def _record(self, k, poses, refs, outs, errors, rms_value, stats, applied, links) -> None:
        if self.recorder is not None:
            for i, states in enumerate(links or ()):
                if states:
                    for level, text in self.link_events.update(self.ids[i], states):
                        self.recorder.event(k, level, text)
            self.recorder.tick(k, poses, refs, outs, errors, rms_value, applied, links)
            if stats is not None:
                self.recorder.stats(k, stats)
