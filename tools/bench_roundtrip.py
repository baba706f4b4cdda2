"""Bare lockstep round-trip floor: one world (zenoh router) and N robot processes.

Each tick the world puts one Sensor message (~200 B) on every robot's sensor
key; every robot answers with one Report; the world starts the next tick once
it holds all N answers. Prints ticks/s, per-tick latency, the robots' peak RSS
and the time from launch to all robots alive.

    python tools/bench_roundtrip.py --robots 6 20 50 --ticks 2000

Robots use the same pattern real robots will: subscribers first, then a
liveliness token; callbacks only hand messages to a queue; the main thread
does the work; a Control STOP message (or the world's token vanishing) ends it.
"""

from __future__ import annotations

import argparse
import os
import queue
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import swarm
from swarm import messages as m
from swarm import transport as t

IDLE_EXIT_S = 30.0  # a robot that hears nothing for this long exits by itself


def robot_main(robot: int, endpoint: str, run_id: str, lowlatency: bool) -> None:
    """One robot process: answer every Sensor with a Report until told to stop."""
    keys = t.Keys(run_id)
    inbox: queue.SimpleQueue[m.Message | None] = queue.SimpleQueue()
    counters = t.Counters()
    config = t.zenoh_config("client", connect=[endpoint], lowlatency=lowlatency)
    with t.Node(config) as node:
        report = node.publisher(keys.report(robot))
        node.subscribe(keys.sensor(robot), t.decoding(inbox.put, counters, kinds=(m.Sensor,)))
        node.subscribe(keys.control(), t.decoding(inbox.put, counters, kinds=(m.Control,)))
        node.watch_alive(keys.world_alive(), lambda _key, alive: alive or inbox.put(None))
        node.declare_alive(keys.robot_alive(robot))  # last: now we are ready
        while True:
            try:
                msg = inbox.get(timeout=IDLE_EXIT_S)
            except queue.Empty:
                break
            if msg is None or isinstance(msg, m.Control):
                break
            reply = m.Report(msg.tick, robot, 0.1, 0.0, *[0.0] * 9)
            report.put(m.encode(reply))


def peak_rss_kb(pid: int) -> int:
    """VmHWM (peak resident set size, kB) of a live process, or -1 if unreadable."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def sensor_message(tick: int, robot: int) -> bytes:
    """A typical Sensor with six readings (about 200 bytes)."""
    readings = tuple(m.Reading(j, 1.0 + j, -0.5 * j, 0.1 * j) for j in range(6))
    nan = float("nan")
    return m.encode(m.Sensor(tick, robot, 0.3, nan, nan, readings))


class Replies:
    """Counts the Reports of the current tick; set ``done`` when all have come."""

    def __init__(self, robots: int) -> None:
        self.robots = robots
        self.tick = -1
        self.count = 0
        self.done = threading.Event()
        self._lock = threading.Lock()

    def start(self, tick: int) -> None:
        with self._lock:
            self.tick, self.count = tick, 0
            self.done.clear()

    def on_report(self, msg: m.Report) -> None:
        with self._lock:
            if msg.tick == self.tick:
                self.count += 1
                if self.count == self.robots:
                    self.done.set()


def run(robots: int, ticks: int, lowlatency: bool) -> dict[str, float]:
    """One benchmark run with ``robots`` robot processes; returns the figures."""
    keys = t.Keys(t.new_run_id())
    endpoint = f"tcp/127.0.0.1:{t.free_tcp_port()}"
    env = dict(os.environ)
    package_root = str(Path(swarm.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
    replies = Replies(robots)
    counters = t.Counters()
    children: list[subprocess.Popen[bytes]] = []
    config = t.zenoh_config("router", listen=[endpoint], lowlatency=lowlatency)
    try:
        with t.Node(config) as world:
            sensors = [world.publisher(keys.sensor(i)) for i in range(robots)]
            control = world.publisher(keys.control())
            world.subscribe(
                keys.all_reports(),
                t.decoding(replies.on_report, counters, senders=range(robots),
                           kinds=(m.Report,)),
            )
            world.declare_alive(keys.world_alive())
            launched = time.perf_counter()
            for i in range(robots):
                argv = [sys.executable, __file__, "--child", str(i), endpoint, keys.run_id]
                children.append(subprocess.Popen(
                    argv + (["--lowlatency"] if lowlatency else []),
                    env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                ))
            expected = {keys.robot_alive(i) for i in range(robots)}
            missing = world.wait_alive(keys.all_robots_alive(), expected, timeout=60.0)
            if missing:
                raise RuntimeError(f"robots not alive after 60 s: {sorted(missing)}")
            ready_s = time.perf_counter() - launched

            tick_s: list[float] = []
            start = time.perf_counter()
            for tick in range(ticks):
                begin = time.perf_counter()
                replies.start(tick)
                for i, pub in enumerate(sensors):
                    pub.put(sensor_message(tick, i))
                if not replies.done.wait(5.0):
                    raise RuntimeError(f"tick {tick}: {replies.count}/{robots} replies in 5 s")
                tick_s.append(time.perf_counter() - begin)
            elapsed = time.perf_counter() - start

            rss = [peak_rss_kb(p.pid) for p in children]
            control.put(m.encode(m.Control(ticks, m.STOP)))
    finally:  # the world has closed: robots see its token vanish, if they missed STOP
        stop_children(children)
    tick_s.sort()
    return {
        "robots": robots,
        "ticks_per_s": ticks / elapsed,
        "tick_median_us": statistics.median(tick_s) * 1e6,
        "tick_p99_us": tick_s[int(0.99 * (len(tick_s) - 1))] * 1e6,
        "ready_s": ready_s,
        "robot_rss_max_mb": max(rss) / 1024,
        "world_rss_mb": peak_rss_kb(os.getpid()) / 1024,
        "dropped": counters.dropped,
    }


def stop_children(children: list[subprocess.Popen[bytes]], grace_s: float = 3.0) -> None:
    """Wait for each child to exit; kill (by PID) whatever is still running after the grace."""
    deadline = time.monotonic() + grace_s
    for child in children:
        try:
            child.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, nargs="+", default=[6, 20, 50])
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--lowlatency", action="store_true", help="zenoh low-latency transport")
    parser.add_argument("--child", nargs=3, metavar=("ID", "ENDPOINT", "RUN_ID"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        robot, endpoint, run_id = args.child
        robot_main(int(robot), endpoint, run_id, args.lowlatency)
        return
    print(f"{'robots':>6} {'ticks/s':>8} {'median us':>9} {'p99 us':>8} "
          f"{'ready s':>7} {'robot RSS MB':>12} {'world RSS MB':>12} {'dropped':>7}")
    for robots in args.robots:
        r = run(robots, args.ticks, args.lowlatency)
        print(f"{r['robots']:>6} {r['ticks_per_s']:>8.0f} {r['tick_median_us']:>9.0f} "
              f"{r['tick_p99_us']:>8.0f} {r['ready_s']:>7.2f} {r['robot_rss_max_mb']:>12.1f} "
              f"{r['world_rss_mb']:>12.1f} {r['dropped']:>7}", flush=True)


if __name__ == "__main__":
    main()
