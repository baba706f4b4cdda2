"""The robot process: one per robot, its controller fed only by what it measures and hears.

It subscribes to its own sensor key only, never to anything global: there the world
sends its readings, each in-neighbour's broadcast (relayed from that neighbour's
report), and STOP. Lockstep (DESIGN.md "Time"): tick k's sensor message holds the
tick-k readings and the in-neighbours' tick-(k-1) broadcasts, so the robot computes
tick k as soon as it arrives and publishes its own report: command, broadcast and
telemetry in one message. It leaves on STOP, and by itself within 2 s when the world's
liveliness token disappears.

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


class RobotLogic:
    """Robot ``robot_id``'s side of the lockstep protocol, without I/O.

    Feed it with :meth:`offer`; when :meth:`ready` is true, :meth:`step` computes the
    next tick and returns its Report (command, broadcast and telemetry in one message).
    A Sensor carries all a tick needs: the readings and, relayed by the world, each
    in-neighbour's tick-(k-1) broadcast. Messages that do not fit (another robot's
    sensor, readings of the wrong neighbours, a tick already done, anything but a
    Sensor) are dropped and counted in ``dropped``.
    """

    def __init__(self, config: Config, robot_id: int):
        if robot_id not in config.ids:
            raise ConfigError([f"{config.name}: --id: robot {robot_id} is not in the config "
                               f"(robots: {config.ids})"])
        self.id = robot_id
        self.sources = [e.source for e in config.in_edges(robot_id)]
        self.controller = controller_for(config, robot_id)
        # None: undelayed lockstep (the fast path); else the impaired in-edges
        self.links = None if config.links.identity else RobotLinks(config, robot_id)
        self.next_tick: int | None = None  # set by the first sensor message
        self._sensors: dict[int, m.Sensor] = {}  # impaired: the ones views may still use
        self.dropped = 0

    def offer(self, msg: m.Message) -> None:
        """Keep a Sensor for its tick, or drop and count the message."""
        if (not isinstance(msg, m.Sensor) or msg.robot != self.id
                or [r.source for r in msg.neighbors] != self.sources
                or (self.next_tick is not None and msg.tick < self.next_tick)):
            self.dropped += 1
            return
        if self.next_tick is None or msg.tick > self.next_tick:
            # the first, or after ticks lost on the way (a robot that fell behind its
            # inbox's ring, say while its process was stopped): counted, and the robot
            # goes on from here
            self.dropped += 0 if self.next_tick is None else msg.tick - self.next_tick
            self.next_tick = msg.tick
        self._sensors[msg.tick] = msg

    def ready(self) -> bool:
        """True when the next tick's sensor message is here."""
        return self.next_tick in self._sensors

    def _view(self, e: int, v: int):
        """In-edge e's data of tick v for links.compose, None if it is gone."""
        sensor = self._sensors.get(v)
        if sensor is None:
            return None
        r = sensor.neighbors[e]
        return r[1:4], sensor.heading, r[5:9]

    def step(self, transport_dropped: int = 0) -> m.Report:
        """Compute the next tick (call only when :meth:`ready`).

        ``transport_dropped``: payloads the transport dropped before decoding, added to
        this robot's own count in the Report it returns."""
        k = self.next_tick
        self.next_tick = k + 1
        dropped = self.dropped + transport_dropped
        if self.links is None:
            sensor = self._sensors.pop(k)
            out = self.controller.step(sensor.heading, [r[1:4] for r in sensor.neighbors],
                                       [r[5:9] for r in sensor.neighbors])
            return m.Report(k, self.id, *out, dropped)
        sensor = self._sensors[k]
        readings, rows, live = compose(self.links.advance(k), sensor.heading, self._view)
        out = self.controller.step(sensor.heading, readings, rows, live)
        oldest = self.links.oldest_needed()
        oldest = k if oldest is None else min(oldest, k)
        self._sensors = {t: s for t, s in self._sensors.items() if t >= oldest}
        return m.Report(k, self.id, *out, dropped, links=self.links.states())


class RealtimeLogic:
    """Robot ``robot_id`` in realtime mode (DESIGN.md "Time"): it acts on every sensor
    message as it arrives, with the freshest view of each in-neighbour delivered so far.

    Each in-edge's messages pass its link (swarm.links) on arrival: the view stamped k
    (the tick-k reading, with the neighbour's broadcast relayed in it) is lost, or delivered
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
            self._send(e, msg.tick, (e, msg.tick, r, msg.heading), now, wall_ns)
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

    def _send(self, e: int, view: int, item: tuple, now: float, wall_ns: int) -> None:
        delays = self.channels[e].fate(view)
        self.stats[e].sent += 1
        if not delays:
            self.stats[e].lost += 1
        for n, d in enumerate(delays):
            copy = (*item, n == 0)
            if d == 0.0:
                self.deliver(copy, wall_ns)
            else:
                self.timers.push(now + d / self.speed, copy)  # d is simulated time

    def deliver(self, item: tuple, wall_ns: int) -> None:
        """A view whose delay has run out reaches the robot. Its latency: of the sensor
        message on the reference link; of the neighbour's broadcast (sent by it, relayed
        by the world) on a robot's link."""
        e, tick, r, heading, first = item
        st = self.stats[e]
        st.delivered += first
        st.duplicates += not first
        held = self.readings[e]
        if held is not None and held[0] >= tick:
            st.stale += 1
            return
        self.readings[e] = (tick, r[1:4], heading, r[5:9])
        if r.sent_ns:
            self.latency[e] = (wall_ns - r.sent_ns) / 1e6 * self.speed

    def due(self, now: float, wall_ns: int) -> None:
        for item in self.timers.pop_due(now):
            self.deliver(item, wall_ns)

    def _view(self, e: int, v: int):
        return self.readings[e][1:]


def run_robot(config: Config, robot_id: int, connect: list[str], run_id: str,
              *, connect_timeout_s: float = 10.0) -> int:
    """Run one robot process until STOP (exit 0) or the world vanishes (exit 3).

    It subscribes to its own sensor key only: the world sends its readings, its
    in-neighbours' broadcasts and STOP there. Lockstep reads that key through a
    transport.Inbox (the fast path); realtime through a callback and a queue, whose
    timed get() serves the link delays' timers."""
    from swarm.transport import Counters, Keys, Node, decoding, zenoh_config

    realtime = config.emulator.mode == "realtime"
    logic = RealtimeLogic(config, robot_id) if realtime else RobotLogic(config, robot_id)
    keys = Keys(run_id)
    counters = Counters()
    world_seen = threading.Event()
    world_gone = threading.Event()
    overrides = {"transport/unicast/open_timeout": int(connect_timeout_s * 1000),
                 **config.emulator.zenoh}
    with Node(zenoh_config("client", connect=connect, overrides=overrides)) as node:
        if realtime:
            inbox: queue.SimpleQueue = queue.SimpleQueue()  # filled by zenoh's thread
            node.subscribe(keys.sensor(robot_id), inbox.put)
        else:
            # a small ring: a robot that falls behind (stopped, then resumed) drops the
            # oldest ticks and goes on from the newest, instead of replaying a backlog
            box = node.inbox(keys.sensor(robot_id), wake_s=0.5, capacity=64)

        def on_world(key: str, alive: bool) -> None:
            if alive:
                world_seen.set()
            elif world_seen.is_set():
                world_gone.set()
                inbox.put(None) if realtime else box.wake()

        node.watch_alive(keys.world_alive(), on_world)
        publisher = node.publisher(keys.report(robot_id))
        take = decoding(lambda msg: msg, counters, senders={m.WORLD},
                        kinds=(m.Sensor, m.Control))
        node.declare_alive(keys.robot_alive(robot_id))  # last: the subscriber is in place
        while True:
            if realtime:
                due = logic.timers.next_due()
                wait = 0.5 if due is None else min(0.5, max(0.0, due - time.monotonic()))
                try:
                    data = inbox.get(timeout=wait)
                except queue.Empty:
                    data = None
                logic.due(time.monotonic(), time.time_ns())
            else:
                data = box.get()
            if world_gone.is_set():
                return EXIT_WORLD_GONE
            msg = None if data is None else take(data)
            if msg is None:  # woken, or a payload dropped and counted
                continue
            if isinstance(msg, m.Control):
                if msg.code == m.STOP:
                    return EXIT_OK
                continue
            if realtime:
                report = logic.on_sensor(msg, time.monotonic(), time.time_ns(),
                                         counters.dropped)
                if report is not None:
                    publisher.put(m.encode(report))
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
