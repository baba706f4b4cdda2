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
import queue
import sys
import threading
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
                self.next_tick = msg.tick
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

    def _step_impaired(self, k: int) -> m.Report:
        sensor = self._sensors[k]
        readings, rows, live = compose(self.links.advance(k), sensor.heading, self._view)
        out = self.controller.step(sensor.heading, readings, rows, live)
        oldest = self.links.oldest_needed()
        oldest = k if oldest is None else min(oldest, k)
        self._sensors = {t: s for t, s in self._sensors.items() if t >= oldest}
        self._reports = {key: r for key, r in self._reports.items() if key[1] >= oldest - 1}
        return m.Report(k, self.id, *out, self.dropped, links=self.links.states())

    def step(self, transport_dropped: int = 0) -> m.Report:
        """Compute the next tick (call only when :meth:`ready`).

        ``transport_dropped``: payloads the transport dropped before decoding, added to
        this robot's own count in the Report it returns."""
        k = self.next_tick
        if self.links is not None:
            report = self._step_impaired(k)
            self.next_tick, self._first = k + 1, False
            return report._replace(dropped=self.dropped + transport_dropped)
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


def run_robot(config: Config, robot_id: int, connect: list[str], run_id: str,
              *, connect_timeout_s: float = 10.0) -> int:
    """Run one robot process until STOP (exit 0) or the world vanishes (exit 3)."""
    from swarm.transport import Counters, Keys, Node, decoding, zenoh_config

    logic = RobotLogic(config, robot_id)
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
        from_world = decoding(inbox.put, counters, senders={m.WORLD}, kinds=(m.Sensor, m.Control))
        node.subscribe(keys.sensor(robot_id), from_world)
        node.subscribe(keys.control(), from_world)
        for j in sorted(logic.in_neighbors):
            node.subscribe(keys.report(j), decoding(inbox.put, counters, senders={j},
                                                    kinds=(m.Report,)))
        node.watch_alive(keys.world_alive(), on_world)
        publisher = node.publisher(keys.report(robot_id))
        node.declare_alive(keys.robot_alive(robot_id))  # last: subscribers are in place
        while True:
            try:
                msg = inbox.get(timeout=0.5)
            except queue.Empty:
                continue
            if msg is WORLD_GONE:
                return EXIT_WORLD_GONE
            if isinstance(msg, m.Control):
                if msg.code == m.STOP:
                    return EXIT_OK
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
