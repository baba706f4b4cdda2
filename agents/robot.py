"""The robot process: one per robot, its controller fed only by what it measures and hears.

It subscribes to its own sensor readings and its in-neighbours' reports, never to
anything global. Lockstep (DESIGN.md "Time"): it computes tick k once it holds its
tick-k readings and each in-neighbour's tick-(k-1) report, then publishes its own
report: command, broadcast and telemetry in one message. It leaves when the world says
STOP, and by itself within 2 s when the world's liveliness token disappears.

:class:`RobotLogic` is the transport-free part (fed messages, returns messages), so it
can be tested with scripted inputs; :func:`run_robot` wires it to zenoh.

    python -m agents.robot CONFIG --id N --connect tcp/HOST:PORT [--run-id ID] [--set k=v]
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import threading
import time
from pathlib import Path

from agents.controller import controller_for
from swarm import messages as m
from swarm.config import Config, config_from_dict, load_config
from swarm.errors import ConfigError
from swarm.links import RobotLinks, compose

EXIT_OK, EXIT_WORLD_GONE, EXIT_ERROR = 0, 3, 1
WORLD_GONE = object()  # inbox sentinel: the world's liveliness token vanished


class RobotLogic:
    """Robot ``robot_id``'s side of the lockstep protocol, without I/O.

    Feed it with :meth:`offer`; when :meth:`ready` is true, :meth:`step` computes the
    next tick and returns its Report (command, broadcast and telemetry in one message).
    Messages that do not fit (another robot's sensor, readings of the wrong neighbours,
    a report from a robot that is not an in-neighbour, a tick already done) are dropped
    and counted in ``dropped``.
    """

    def __init__(self, config: Config, robot_id: int):
        if robot_id not in config.ids:
            raise ConfigError([f"{config.name}: --id: robot {robot_id} is not in the config "
                               f"(robots: {config.ids})"])
        self.id = robot_id
        self.sources = [e.source for e in config.in_edges(robot_id)]
        self.in_neighbors = {s for s in self.sources if s != m.REFERENCE}
        self.controller = controller_for(config, robot_id)
        # None: undelayed lockstep (the fast path); else the impaired in-edges
        self.links = None if config.links.identity else RobotLinks(config, robot_id)
        self.next_tick: int | None = None  # set by the first sensor message
        self._first = True
        self._start = 0  # first tick of this (re)join: reports before it never come
        self._sensors: dict[int, m.Sensor] = {}
        self._reports: dict[tuple[int, int], m.Report] = {}
        self.dropped = 0

    def offer(self, msg: m.Message) -> None:
        """Keep a Sensor or an in-neighbour's Report for later ticks, or drop and count it."""
        if isinstance(msg, m.Sensor):
            if (msg.robot != self.id or [r.source for r in msg.neighbors] != self.sources
                    or (self.next_tick is not None and msg.tick < self.next_tick)):
                self.dropped += 1
                return
            if self.next_tick is None:
                self.next_tick = self._start = msg.tick
            elif msg.tick > self.next_tick and self.next_tick in self._sensors:
                # the world has moved past a tick we could not finish (it holds us at
                # rest): drop what is left of it and rejoin at this tick
                self.dropped += len([t for t in self._sensors
                                     if self.next_tick <= t < msg.tick])
                self._sensors = {}
                self._reports = {key: r for key, r in self._reports.items()
                                 if key[1] >= msg.tick - 1}
                self.next_tick, self._first, self._start = msg.tick, True, msg.tick
            self._sensors[msg.tick] = msg
        elif isinstance(msg, m.Report):
            if msg.sender not in self.in_neighbors:
                self.dropped += 1
                return
            if self.links is not None:  # keep what a pending or held view may use
                oldest = self.links.oldest_needed()
                if oldest is not None and msg.tick < oldest - 1:
                    return  # no view will use it (its link lost it): not a misfit
            elif self.next_tick is not None and msg.tick < self.next_tick - 1:
                self.dropped += 1
                return
            self._reports[(msg.sender, msg.tick)] = msg
        else:
            self.dropped += 1

    def ready(self) -> bool:
        """True when the next tick's readings and the neighbours' last reports are here."""
        k = self.next_tick
        if k is None or k not in self._sensors:
            return False
        if self.links is not None:  # wait only for the reports of the views in use
            return all(v is None or self._has_report(e, v)
                       for e, v in enumerate(self.links.advance(k)))
        if self._first:  # tick 0, or a robot (re)joining: neighbours start unknown (at rest)
            return True
        return all(r.held or (r.source, k - 1) in self._reports
                   for r in self._sensors[k].neighbors if r.source != m.REFERENCE)

    def _has_report(self, e: int, v: int) -> bool:
        sensor = self._sensors.get(v)
        if sensor is None or v <= self._start:
            return True  # gone (a rejoin dropped it) or from before this start: at rest
        r = sensor.neighbors[e]
        return r.source == m.REFERENCE or r.held or (r.source, v - 1) in self._reports

    def _view(self, e: int, v: int):
        """In-edge e's data of tick v for links.compose, None if it is gone."""
        sensor = self._sensors.get(v)
        if sensor is None:
            return None
        r = sensor.neighbors[e]
        if r.source == m.REFERENCE:
            row = (sensor.v_d, sensor.omega_d, sensor.v_d, sensor.omega_d)
        else:
            b = None if r.held else self._reports.get((r.source, v - 1))
            row = (0.0, 0.0, 0.0, 0.0) if b is None else (b.v, b.omega, b.ref_v, b.ref_omega)
        return (r.rel_x, r.rel_y, r.rel_heading), sensor.heading, row

    def _step_impaired(self, k: int, transport_dropped: int) -> m.Report:
        sensor = self._sensors[k]
        readings, rows, live = compose(self.links.advance(k), sensor.heading, self._view)
        out = self.controller.step(sensor.heading, readings, rows, live)
        oldest = self.links.oldest_needed()
        oldest = k if oldest is None else min(oldest, k)
        self._sensors = {t: s for t, s in self._sensors.items() if t >= oldest}
        self._reports = {key: r for key, r in self._reports.items() if key[1] >= oldest - 1}
        return m.Report(k, self.id, *out, self.dropped + transport_dropped,
                        links=self.links.states())

    def step(self, transport_dropped: int = 0) -> m.Report:
        """Compute the next tick (call only when :meth:`ready`).

        ``transport_dropped``: payloads the transport dropped before decoding, added to
        this robot's own count in the Report it returns."""
        k = self.next_tick
        if self.links is not None:
            report = self._step_impaired(k, transport_dropped)
            self.next_tick, self._first = k + 1, False
            return report
        sensor = self._sensors.pop(k)
        rows = []
        for r in sensor.neighbors:
            if r.source == m.REFERENCE:
                rows.append((sensor.v_d, sensor.omega_d, sensor.v_d, sensor.omega_d))
            else:
                b = self._reports.pop((r.source, k - 1), None)
                rows.append((0.0, 0.0, 0.0, 0.0) if b is None or r.held
                            else (b.v, b.omega, b.ref_v, b.ref_omega))
        out = self.controller.step(sensor.heading, [(r.rel_x, r.rel_y, r.rel_heading)
                                                    for r in sensor.neighbors], rows)
        self.next_tick = k + 1
        self._first = False
        for key in [key for key in self._reports if key[1] < k]:
            del self._reports[key]
        return m.Report(k, self.id, *out, self.dropped + transport_dropped)


class RealtimeLogic:
    """Robot ``robot_id`` in realtime mode (DESIGN.md "Time"): it acts on every sensor
    message as it arrives, with the freshest view of each in-neighbour delivered so far.

    Each in-edge's messages pass its link (swarm.links) on arrival: the view stamped k
    (the tick-k reading, and the neighbour's tick-(k-1) report) is lost, or delivered
    after its drawn delay, a wall-clock delay on top of the transport's, through a
    :class:`swarm.links.TimerQueue` served by the main loop (never a sleep in a zenoh
    callback). Delays and measured latencies are simulated time: at ``emulator.speed``
    X a 100 ms delay waits 100 / X wall ms, and a latency measured as L wall ms is
    logged as X * L. Times: ``now`` is time.monotonic(), ``wall_ns`` time.time_ns().
    """

    def __init__(self, config: Config, robot_id: int):
        from swarm.links import EDGE, Channel, ChannelStats, TimerQueue, stale_ticks

        self.inner = RobotLogic(config, robot_id)  # id check, controller, in-neighbours
        self.id, self.controller = robot_id, self.inner.controller
        seed = config.run.seed
        self.sources = self.inner.sources
        self.channels = [Channel(config.links.profile(s, robot_id), seed, EDGE, s, robot_id)
                         for s in self.sources]
        self.stats = [ChannelStats() for _ in self.sources]
        self.stale_ticks = stale_ticks(config.links.stale_after_s, config.run.dt_s)
        self.timers = TimerQueue()
        self.speed = config.emulator.speed  # simulated seconds per wall second
        self.readings: list[tuple | None] = [None] * len(self.sources)  # freshest per edge
        self.reports: dict[int, tuple] = {}  # source -> (tick, report row), the freshest
        self.latency = [math.nan] * len(self.sources)
        self.dropped = 0
        self.tick = -1  # the newest sensor tick acted on

    def on_sensor(self, msg: m.Sensor, now: float, wall_ns: int,
                  transport_dropped: int = 0) -> m.Report | None:
        """A sensor message arrived: pass its readings through the links, act, report."""
        if (msg.robot != self.id or [r.source for r in msg.neighbors] != self.sources
                or msg.tick <= self.tick):  # a misfit, or a replayed or reordered old one
            self.dropped += 1
            return None
        self.tick = msg.tick
        for e, r in enumerate(msg.neighbors):
            ref = (msg.v_d, msg.omega_d, msg.v_d, msg.omega_d) if r.source == m.REFERENCE \
                else None
            self._send(e, msg.tick, ("reading", e, msg.tick, r, msg.heading, ref,
                                     msg.stamp_ns), now, wall_ns, count=True)
        k = msg.tick
        views = [None if got is None or k - got[0] > self.stale_ticks else got[0]
                 for got in self.readings]
        readings, rows, live = compose(views, msg.heading, self._view)
        out = self.controller.step(msg.heading, readings, rows, live)
        states = tuple(m.LinkState(-1 if v is None else k - v, st.sent, st.delivered, st.lost,
                                   st.duplicates, lat)
                       for v, st, lat in zip(views, self.stats, self.latency, strict=True))
        return m.Report(k, self.id, *out, self.dropped + transport_dropped, time.time_ns(),
                        states)

    def on_report(self, msg: m.Report, now: float, wall_ns: int) -> None:
        """An in-neighbour's report arrived: it travels with the view stamped tick + 1
        (one too old to be used before it goes stale is not sent through the link)."""
        if msg.tick + 1 < self.tick - self.stale_ticks:
            return
        for e, s in enumerate(self.sources):
            if s == msg.sender:
                row = (msg.v, msg.omega, msg.ref_v, msg.ref_omega)
                self._send(e, msg.tick + 1, ("report", e, msg.tick, row, msg.stamp_ns), now,
                           wall_ns, count=False)

    def _send(self, e: int, view: int, item: tuple, now: float, wall_ns: int,
              count: bool) -> None:
        delays = self.channels[e].fate(view)
        if count:
            self.stats[e].sent += 1
            if not delays:
                self.stats[e].lost += 1
        for n, d in enumerate(delays):
            copy = (*item, count and n == 0, count and n > 0)
            if d == 0.0:
                self.deliver(copy, wall_ns)
            else:
                self.timers.push(now + d / self.speed, copy)  # d is simulated time

    def deliver(self, item: tuple, wall_ns: int) -> None:
        """A message whose delay has run out reaches the robot."""
        if item[0] == "reading":
            _, e, tick, r, heading, ref, stamp, first, extra = item
            st = self.stats[e]
            st.delivered += first
            st.duplicates += extra
            held = self.readings[e]
            if held is not None and held[0] >= tick:
                st.stale += 1
                return
            self.readings[e] = (tick, (r.rel_x, r.rel_y, r.rel_heading), heading, ref, r.held)
            if ref is not None:  # the reference link: its latency is the sensor's
                self.latency[e] = (wall_ns - stamp) / 1e6 * self.speed
        else:
            _, e, tick, row, stamp, _, _ = item
            source = self.sources[e]
            held = self.reports.get(source)
            if held is None or held[0] < tick:
                self.reports[source] = (tick, row)
                self.latency[e] = (wall_ns - stamp) / 1e6 * self.speed  # robot -> robot

    def due(self, now: float, wall_ns: int) -> None:
        for item in self.timers.pop_due(now):
            self.deliver(item, wall_ns)

    def _view(self, e: int, v: int):
        tick, reading, heading, ref, held = self.readings[e]
        if ref is not None:
            return reading, heading, ref
        got = None if held else self.reports.get(self.sources[e])
        return reading, heading, (0.0, 0.0, 0.0, 0.0) if got is None else got[1]


def run_robot(config: Config, robot_id: int, connect: list[str], run_id: str,
              *, connect_timeout_s: float = 10.0) -> int:
    """Run one robot process until STOP (exit 0) or the world vanishes (exit 3)."""
    from swarm.transport import Counters, Keys, Node, decoding, zenoh_config

    realtime = config.emulator.mode == "realtime"
    logic = RealtimeLogic(config, robot_id) if realtime else RobotLogic(config, robot_id)
    keys = Keys(run_id)
    inbox: queue.SimpleQueue = queue.SimpleQueue()  # filled by zenoh threads, read here only
    counters = Counters()
    world_seen = threading.Event()

    def on_world(key: str, alive: bool) -> None:
        if alive:
            world_seen.set()
        elif world_seen.is_set():
            inbox.put(WORLD_GONE)

    overrides = {"transport/unicast/open_timeout": int(connect_timeout_s * 1000),
                 **config.emulator.zenoh}
    with Node(zenoh_config("client", connect=connect, overrides=overrides)) as node:
        # the neighbours' reports first: a report the robot needs is always published
        # after the first sensor message it gets, so it is then already subscribed to
        for j in sorted(logic.inner.in_neighbors if realtime else logic.in_neighbors):
            node.subscribe(keys.report(j), decoding(inbox.put, counters, senders={j},
                                                    kinds=(m.Report,)))
        from_world = decoding(inbox.put, counters, senders={m.WORLD}, kinds=(m.Sensor, m.Control))
        node.subscribe(keys.sensor(robot_id), from_world)
        node.subscribe(keys.control(), from_world)
        node.watch_alive(keys.world_alive(), on_world)
        publisher = node.publisher(keys.report(robot_id))
        node.declare_alive(keys.robot_alive(robot_id))  # last: subscribers are in place
        while True:
            wait = 0.5
            if realtime and (due := logic.timers.next_due()) is not None:
                wait = min(wait, max(0.0, due - time.monotonic()))
            try:
                msg = inbox.get(timeout=wait)
            except queue.Empty:
                msg = None
            if realtime:
                logic.due(time.monotonic(), time.time_ns())
            if msg is None:
                continue
            if msg is WORLD_GONE:
                return EXIT_WORLD_GONE
            if isinstance(msg, m.Control):
                if msg.code == m.STOP:
                    return EXIT_OK
                continue
            if realtime:
                if isinstance(msg, m.Sensor):
                    report = logic.on_sensor(msg, time.monotonic(), time.time_ns(),
                                             counters.dropped)
                    if report is not None:
                        publisher.put(m.encode(report))
                else:
                    logic.on_report(msg, time.monotonic(), time.time_ns())
                continue
            logic.offer(msg)
            while logic.ready():
                publisher.put(m.encode(logic.step(transport_dropped=counters.dropped)))


def load_any(path: str | Path, sets: list[str] | None = None) -> Config:
    """A config from TOML (with --set) or from the JSON a launcher wrote."""
    path = Path(path)
    if path.suffix == ".json":
        return config_from_dict(json.loads(path.read_text()), path.name)
    return load_config(path, sets)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.robot", description=__doc__
                                     .splitlines()[0])
    parser.add_argument("config", help="topology config (TOML, or JSON from a launcher)")
    parser.add_argument("--id", type=int, required=True, help="robot id")
    parser.add_argument("--connect", action="append", required=True,
                        help="zenoh endpoint of the world, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", default=None, help="run id (default: from the config)")
    parser.add_argument("--set", action="append", default=[], help="dotted.key=value")
    args = parser.parse_args(argv)
    from swarm.errors import SwarmError

    try:
        config = load_any(args.config, args.set)
        run_id = args.run_id or default_run_id(config)
        return run_robot(config, args.id, args.connect, run_id)
    except SwarmError as exc:
        print(f"robot {args.id}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return 130


def default_run_id(config: Config) -> str:
    """A run id both sides derive from the same effective config (for by-hand starts)."""
    import hashlib

    blob = json.dumps(config.raw, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


if __name__ == "__main__":
    sys.exit(main())
