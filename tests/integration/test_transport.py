"""swarm.transport over real zenoh sessions and real processes, loopback only.

Star topology: a router Node listening on tcp/127.0.0.1:<free port>, clients
connected to it. Readiness is always established by liveliness tokens declared
after subscribers; every wait is bounded; child processes are killed by PID.
"""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

import swarm
from swarm import messages as m
from swarm import transport as t

WAIT_S = 5.0  # upper bound of any single wait; tests normally finish far sooner

SAMPLES: list[m.Message] = [
    m.Sensor(4, 1, 0.25, float("inf"), -1.5, (m.Reading(m.REFERENCE, 1.0, -2.0, 0.5),
                                              m.Reading(2, 0.0, 3.0, -3.0))),
    m.Report(6, 3, 0.2, 0.1, 0.3, -0.1, 1.0, 0.5, -0.5, 0.01, 2.0, 0.3, -0.2, 5),
    m.Control(7, m.STOP),
]

# A child robot-like process: forwards every payload from IN_KEY to OUT_KEY,
# declares its liveliness token last, and exits when its stdin closes.
CHILD = textwrap.dedent(
    """
    import sys
    from swarm import transport as t
    endpoint, alive_key, in_key, out_key = sys.argv[1:5]
    with t.Node(t.zenoh_config("client", connect=[endpoint])) as node:
        if in_key:
            out = node.publisher(out_key)
            node.subscribe(in_key, out.put)
        node.declare_alive(alive_key)
        sys.stdin.read()
    """
)

# A child that dies of an uncaught exception once a callback has run: that starts
# zenoh's non-daemon callback thread, which hangs the exit unless the node closes.
CRASHING_CHILD = textwrap.dedent(
    """
    import sys, threading
    from swarm import transport as t
    with t.Node(t.zenoh_config("client", connect=[sys.argv[1]])) as node:
        called = threading.Event()
        node.subscribe("swarm/x/sensor/0", lambda data: called.set())
        node.publisher("swarm/x/sensor/0").put(b"x")
        assert called.wait(5.0)
        raise RuntimeError("crash on purpose")
    """
)


def spawn(script: str, *args: str) -> subprocess.Popen[bytes]:
    """Start ``python -c script args`` with the swarm package importable."""
    env = dict(os.environ)
    root = str(Path(swarm.__file__).resolve().parent.parent)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
    )


def reap(proc: subprocess.Popen[bytes]) -> None:
    """Kill ``proc`` by PID if it still runs, and wait for it."""
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=WAIT_S)
    for pipe in (proc.stdin, proc.stderr):
        if pipe is not None:
            pipe.close()


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{t.free_tcp_port()}"


@pytest.fixture
def router(endpoint: str) -> Iterator[t.Node]:
    with t.Node(t.zenoh_config("router", listen=[endpoint])) as node:
        yield node


@pytest.fixture
def keys() -> t.Keys:
    return t.Keys(t.new_run_id())


def client(endpoint: str) -> t.Node:
    return t.Node(t.zenoh_config("client", connect=[endpoint]))


def collect(
    node: t.Node,
    key_expr: str,
    counters: t.Counters | None = None,
    senders: set[int] | None = None,
    kinds: tuple[type, ...] | None = None,
) -> queue.SimpleQueue[m.Message]:
    """Subscribe ``key_expr`` through the decoding wrapper into a queue."""
    inbox: queue.SimpleQueue[m.Message] = queue.SimpleQueue()
    wrapped = t.decoding(inbox.put, counters or t.Counters(), senders=senders, kinds=kinds)
    node.subscribe(key_expr, wrapped)
    return inbox


def test_every_message_type_between_two_clients(
    router: t.Node, endpoint: str, keys: t.Keys
) -> None:
    with client(endpoint) as sender, client(endpoint) as receiver:
        inbox = collect(receiver, keys.sensor(1))
        receiver.declare_alive(keys.robot_alive(1))
        assert not router.wait_alive(keys.all_robots_alive(), {keys.robot_alive(1)}, WAIT_S)
        pub = sender.publisher(keys.sensor(1))
        for msg in SAMPLES:
            pub.put(m.encode(msg))
        assert [inbox.get(timeout=WAIT_S) for _ in SAMPLES] == SAMPLES


def test_inbox_returns_payloads_in_order_and_none_when_woken(
    router: t.Node, endpoint: str, keys: t.Keys
) -> None:
    """The world's and the robots' fast path: a zenoh ring channel read by one thread.
    Payloads arrive in order (an empty one too: only the inbox's own token wakes it),
    wake() makes get() return None at once, and the helper wakes it every wake_s."""
    with client(endpoint) as sender, client(endpoint) as receiver:
        box = receiver.inbox(keys.all_reports(), wake_s=0.2)
        receiver.declare_alive(keys.robot_alive(1))
        assert not router.wait_alive(keys.all_robots_alive(), {keys.robot_alive(1)}, WAIT_S)
        payloads = [m.encode(msg) for msg in SAMPLES] + [b"", b"wake"]
        pub = sender.publisher(keys.report(2))
        for data in payloads:
            pub.put(data)
        got = []
        deadline = time.monotonic() + WAIT_S
        while len(got) < len(payloads) and time.monotonic() < deadline:
            data = box.get()
            if data is not None:
                got.append(data)
        assert got == payloads
        box.wake()
        assert box.get() is None
        assert box.get() is None  # nothing else is sent: the periodic wake returns it


def test_every_message_type_through_a_child_process(
    router: t.Node, endpoint: str, keys: t.Keys
) -> None:
    inbox = collect(router, keys.report(0))
    child = spawn(CHILD, endpoint, keys.robot_alive(0), keys.sensor(0), keys.report(0))
    try:
        assert not router.wait_alive(keys.all_robots_alive(), {keys.robot_alive(0)}, WAIT_S)
        pub = router.publisher(keys.sensor(0))
        for msg in SAMPLES:
            pub.put(m.encode(msg))
        assert [inbox.get(timeout=WAIT_S) for _ in SAMPLES] == SAMPLES
        assert child.stdin is not None
        child.stdin.close()  # asks the child to leave cleanly
        assert child.wait(timeout=WAIT_S) == 0
    finally:
        reap(child)


def test_killed_child_is_reported_gone(router: t.Node, endpoint: str, keys: t.Keys) -> None:
    changes: queue.SimpleQueue[tuple[str, bool]] = queue.SimpleQueue()
    router.watch_alive(keys.all_robots_alive(), lambda key, alive: changes.put((key, alive)))
    child = spawn(CHILD, endpoint, keys.robot_alive(3), "", "")
    try:
        assert changes.get(timeout=WAIT_S) == (keys.robot_alive(3), True)
        assert router.alive(keys.all_robots_alive()) == {keys.robot_alive(3)}
        child.kill()
        killed = time.monotonic()
        assert changes.get(timeout=2.0) == (keys.robot_alive(3), False)
        assert time.monotonic() - killed < 2.0
        assert router.alive(keys.all_robots_alive()) == set()
    finally:
        reap(child)


def test_uncaught_exception_in_a_child_does_not_hang(router: t.Node, endpoint: str) -> None:
    child = spawn(CRASHING_CHILD, endpoint)
    try:
        assert child.wait(timeout=WAIT_S) == 1
        assert child.stderr is not None
        assert b"crash on purpose" in child.stderr.read()
    finally:
        reap(child)


def test_two_runs_on_one_router_are_isolated(router: t.Node, endpoint: str) -> None:
    run_a, run_b = t.Keys(t.new_run_id()), t.Keys(t.new_run_id())
    with client(endpoint) as robot_a, client(endpoint) as robot_b:
        inbox_a = collect(robot_a, f"{run_a.prefix}/**")
        inbox_b = collect(robot_b, f"{run_b.prefix}/**")
        robot_a.declare_alive(run_a.robot_alive(0))
        robot_b.declare_alive(run_b.robot_alive(0))
        assert not router.wait_alive(run_a.all_robots_alive(), {run_a.robot_alive(0)}, WAIT_S)
        assert not router.wait_alive(run_b.all_robots_alive(), {run_b.robot_alive(0)}, WAIT_S)
        assert router.alive(f"{run_a.prefix}/**") == {run_a.robot_alive(0)}

        # Each run's message is put after the other's: had it leaked, it would arrive first.
        pub_a, pub_b = router.publisher(run_a.sensor(0)), router.publisher(run_b.sensor(0))
        sensor_a = m.Sensor(1, 0, 0.0, 0.0, 0.0)
        sensor_b = m.Sensor(2, 0, 0.0, 0.0, 0.0)
        pub_b.put(m.encode(sensor_b))
        pub_a.put(m.encode(sensor_a))
        pub_b.put(m.encode(sensor_b))
        assert inbox_a.get(timeout=WAIT_S) == sensor_a
        assert inbox_b.get(timeout=WAIT_S) == sensor_b
        assert inbox_b.get(timeout=WAIT_S) == sensor_b
        assert inbox_a.empty() and inbox_b.empty()


def test_bad_payloads_are_counted_and_dropped(
    router: t.Node, endpoint: str, keys: t.Keys
) -> None:
    counters = t.Counters()
    with client(endpoint) as robot:
        inbox = collect(robot, keys.report(2), counters, senders={2}, kinds=(m.Report,))
        robot.declare_alive(keys.robot_alive(5))
        assert not router.wait_alive(keys.all_robots_alive(), {keys.robot_alive(5)}, WAIT_S)
        good = m.Report(9, 2, *[0.1] * 11)
        pub = router.publisher(keys.report(2))
        for payload in [
            b"",
            bytes([m.VERSION]) + b"\x02garbage",  # right version, truncated body
            b"\x07" + m.encode(good)[1:],  # another version
            m.encode(m.Report(9, 4, *[0.1] * 11)),  # unknown sender
            m.encode(m.Control(9, m.STOP)),  # wrong kind for this key
            m.encode(good),
        ]:
            pub.put(payload)
        assert inbox.get(timeout=WAIT_S) == good  # the last one: all before it were handled
    assert inbox.empty()
    assert counters.snapshot() == {
        "received": 6,
        "decoded": 1,
        "dropped_malformed": 2,
        "dropped_version": 1,
        "dropped_unknown_sender": 1,
        "dropped_unexpected_kind": 1,
    }
    assert counters.dropped == 5


def test_close_is_idempotent(endpoint: str) -> None:
    node = t.Node(t.zenoh_config("router", listen=[endpoint])).open()
    node.subscribe("swarm/x/control", lambda data: None)
    node.close()
    node.close()
    with pytest.raises(RuntimeError):
        node.publisher("swarm/x/control")


def test_client_without_router_fails_fast(endpoint: str) -> None:
    start = time.monotonic()
    with pytest.raises(RuntimeError):
        client(endpoint).open()
    assert time.monotonic() - start < WAIT_S


@pytest.mark.parametrize("run_id", ["", "a/b", "a*", "x" * 65, "ab$", "a b"])
def test_bad_run_ids_are_refused(run_id: str) -> None:
    with pytest.raises(ValueError):
        t.Keys(run_id)


def test_keys_layout() -> None:
    keys = t.Keys("ab12_-")
    assert keys.sensor(3) == "swarm/ab12_-/sensor/3"
    assert keys.robot_alive(3) == "swarm/ab12_-/alive/robot/3"
    assert keys.world_alive() == "swarm/ab12_-/alive/world"
    with pytest.raises(ValueError):
        keys.report(-1)
    t.Keys(t.new_run_id())  # generated ids are valid


def test_config_settings_and_overrides() -> None:
    config = t.zenoh_config(
        "client", connect=["tcp/127.0.0.1:7447"], overrides={"transport/unicast/max_links": 2}
    )
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("transport/shared_memory/enabled") == "false"
    assert config.get_json("transport/unicast/max_links") == "2"
    assert config.get_json("listen/endpoints") == "[]"
    with pytest.raises(ValueError):
        t.zenoh_config("client", overrides={"no/such/key": 1})
    with pytest.raises(ValueError):
        t.zenoh_config("server")
