"""Zenoh transport: the only module of the project that imports zenoh.

A run is a star: the world's session is a zenoh router listening on
``tcp/127.0.0.1:<port>``; every robot is a client connected to it. All keys of
one run live under ``swarm/<run_id>/`` (see :class:`Keys`).

Rules this module follows (measured, see shared/DEPENDENCIES.md):

- No scouting delay, no multicast or gossip scouting, no shared memory, and
  ``listen`` is always explicit.
- Callbacks run on zenoh's threads. They must never block or sleep: hand the
  data to a queue or set an event, and return.
- A session with Python callbacks keeps a non-daemon thread alive: always close
  it (``with Node(...)`` or try/finally), or the interpreter hangs at exit.
- Readiness is known through liveliness: declare subscribers first, then the
  token; the other side waits until a liveliness query lists every token.
"""

from __future__ import annotations

import json
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass, field, fields
from typing import Any

import zenoh

from swarm import messages
from swarm.errors import TransportError, TransportSettingError

_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (another process may take it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def zenoh_config(
    mode: str,
    *,
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    lowlatency: bool = False,
    overrides: dict[str, object] | None = None,
) -> zenoh.Config:
    """A zenoh config for this project.

    ``mode``: "router", "peer" or "client". ``listen``/``connect``: zenoh
    endpoints such as ``tcp/127.0.0.1:7447`` (nothing is listened on unless
    given). ``lowlatency`` switches to zenoh's low-latency transport, which
    requires QoS off. ``overrides`` maps zenoh json5 key paths (e.g.
    ``"transport/unicast/open_timeout"``) to JSON-serialisable values and is
    applied last. Raises ValueError for a bad mode, key or value.
    """
    if mode not in ("router", "peer", "client"):
        raise TransportSettingError(f"zenoh mode must be router, peer or client, not {mode!r}")
    settings: dict[str, object] = {
        "mode": mode,
        "listen/endpoints": list(listen),
        "connect/endpoints": list(connect),
        "scouting/delay": 0,
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
        "transport/shared_memory/enabled": False,
    }
    if lowlatency:
        settings["transport/unicast/lowlatency"] = True
        settings["transport/unicast/qos/enabled"] = False
    settings.update(overrides or {})
    config = zenoh.Config()
    for key, value in settings.items():
        try:
            config.insert_json5(key, json.dumps(value))
        except (zenoh.ZError, TypeError) as exc:
            raise TransportSettingError(f"zenoh setting {key} = {value!r} rejected: {exc}") \
                from None
    return config


def new_run_id() -> str:
    """A short random run id (8 hex digits)."""
    return os.urandom(4).hex()  # not `secrets`: it loads OpenSSL, ~4 MB per process


@dataclass(frozen=True)
class Keys:
    """The key expressions of one run, all under ``swarm/<run_id>/``.

    Robot ids are non-negative integers. Liveliness names are ``world`` and
    ``robot/<i>``.
    """

    run_id: str

    def __post_init__(self) -> None:
        if not isinstance(self.run_id, str) or not _RUN_ID.fullmatch(self.run_id):
            raise TransportSettingError(
                f"run id must be 1-64 characters of [A-Za-z0-9_-], not {self.run_id!r}"
            )

    @property
    def prefix(self) -> str:
        return f"swarm/{self.run_id}"

    def sensor(self, robot: int) -> str:
        """World -> robot: its Sensor messages."""
        return f"{self.prefix}/sensor/{_robot_id(robot)}"

    def report(self, robot: int) -> str:
        """Robot -> world and its out-neighbours: its Report messages."""
        return f"{self.prefix}/report/{_robot_id(robot)}"

    def all_reports(self) -> str:
        """Key expression matching every robot's report key."""
        return f"{self.prefix}/report/*"

    def alive(self, name: str) -> str:
        """Liveliness key of a process, e.g. ``alive("world")``, ``alive("robot/3")``."""
        return f"{self.prefix}/alive/{name}"

    def robot_alive(self, robot: int) -> str:
        return self.alive(f"robot/{_robot_id(robot)}")

    def world_alive(self) -> str:
        return self.alive("world")

    def all_robots_alive(self) -> str:
        """Key expression matching every robot's liveliness key."""
        return self.alive("robot/*")


def _robot_id(robot: int) -> int:
    if not isinstance(robot, int) or isinstance(robot, bool) or robot < 0:
        raise TransportSettingError(f"robot id must be a non-negative int, not {robot!r}")
    return robot


class Publisher:
    """Puts raw bytes on one key (reliable, blocks rather than drops when congested)."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self._publisher = publisher
        self.key = str(publisher.key_expr)

    def put(self, data: bytes) -> None:
        self._publisher.put(data)


class Inbox:
    """The samples on one key expression, read by one thread: :meth:`get` blocks until a
    payload arrives and returns it, or returns None when the inbox is woken.

    The hot path of lockstep: zenoh hands each sample to the reading thread through
    its own ring channel. A Python callback (:meth:`Node.subscribe`) costs a Python
    thread per subscriber and a hand-off to the reader on top: measured on the bare
    lockstep round trip, reading reports this way cut the world's CPU per tick by
    ~20 % (docs/PERFORMANCE.md). A wake is a session-local put of this inbox's own
    random token on a key of ``key_expr`` (``*`` read as ``wake``): a helper thread
    puts one every ``wake_s`` seconds, so the reader notices deadlines, flags and
    signals (Ctrl-C is only raised once it is back in Python); :meth:`wake` puts one
    now, from any thread. Every other payload, empty ones included, is data. The ring
    keeps the newest ``capacity`` samples, so a stalled reader never blocks zenoh's
    threads (with a router in the process, that would stall every robot).
    """

    def __init__(self, session: zenoh.Session, key_expr: str, *, wake_s: float,
                 capacity: int) -> None:
        self._session, self._key = session, key_expr.replace("*", "wake")
        self._token = os.urandom(8)
        self._subscriber = session.declare_subscriber(
            key_expr, zenoh.handlers.RingChannel(capacity))
        self._closed = threading.Event()
        self._waker = threading.Thread(target=self._wake_every, args=(wake_s,), daemon=True,
                                       name=f"inbox-wake {key_expr}")
        self._waker.start()

    def get(self) -> bytes | None:
        """The next payload, or None if woken first."""
        data = self._subscriber.recv().payload.to_bytes()
        return None if data == self._token else data

    def wake(self) -> None:
        """Make the reader's :meth:`get` return (None) soon; safe from any thread."""
        if not self._closed.is_set():
            try:
                self._session.put(self._key, self._token,
                                  allowed_destination=zenoh.Locality.SESSION_LOCAL)
            except zenoh.ZError:
                pass  # the session is closing

    def _wake_every(self, period_s: float) -> None:
        while not self._closed.wait(period_s):
            self.wake()

    def close(self) -> None:
        self._closed.set()
        self._waker.join(timeout=1.0)


class Node:
    """One zenoh session, as a context manager.

    ``with Node(zenoh_config("client", connect=[...])) as node: ...``.
    Everything declared through the node lives until :meth:`close`.
    Callbacks given to :meth:`subscribe` and :meth:`watch_alive` run on
    zenoh's threads and must not block. Never call :meth:`close` from a callback.
    """

    def __init__(self, config: zenoh.Config) -> None:
        self._config = config
        self._session: zenoh.Session | None = None
        self._keep: list[Any] = []  # declared entities, kept referenced until close
        self._inboxes: list[Inbox] = []

    def open(self) -> Node:
        """Open the session (raises RuntimeError if no router answers); returns self."""
        if self._session is not None:
            raise RuntimeError("node is already open")
        try:
            self._session = zenoh.open(self._config)
        except zenoh.ZError as exc:
            raise TransportError(f"cannot open zenoh session: {exc}") from None
        return self

    def __enter__(self) -> Node:
        return self if self._session is not None else self.open()

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("node is not open")
        return self._session

    def publisher(self, key: str) -> Publisher:
        """A publisher on ``key``."""
        pub = self.session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._keep.append(pub)
        return Publisher(pub)

    def subscribe(self, key_expr: str, callback: Callable[[bytes], None]) -> None:
        """Call ``callback(payload)`` for every sample put on ``key_expr``.

        Runs on a zenoh thread: the callback must return quickly and never
        block. An exception it raises is printed by zenoh and the sample lost.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            callback(sample.payload.to_bytes())

        self._keep.append(self.session.declare_subscriber(key_expr, on_sample))

    def inbox(self, key_expr: str, *, wake_s: float, capacity: int = 4096) -> Inbox:
        """An :class:`Inbox` on ``key_expr`` (closed with the node)."""
        box = Inbox(self.session, key_expr, wake_s=wake_s, capacity=capacity)
        self._inboxes.append(box)
        return box

    def declare_alive(self, key: str) -> None:
        """Declare a liveliness token on ``key``; it vanishes when the node closes or dies."""
        self._keep.append(self.session.liveliness().declare_token(key))

    def alive(self, key_expr: str, timeout: float = 1.0) -> set[str]:
        """Keys of the liveliness tokens matching ``key_expr`` now (waits at most ``timeout`` s)."""
        found: list[str] = []
        done = threading.Event()

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is not None:
                found.append(str(reply.ok.key_expr))

        handler = zenoh.handlers.Callback(on_reply, done.set)
        self.session.liveliness().get(key_expr, handler, timeout=timeout)
        done.wait(timeout + 1.0)  # Event.wait, unlike a zenoh recv, lets Ctrl-C through
        return set(found)

    def wait_alive(self, key_expr: str, expected: Collection[str], timeout: float) -> set[str]:
        """Query liveliness until every key in ``expected`` is alive or ``timeout`` s pass.

        Returns the keys still missing (empty when all are alive).
        """
        deadline = time.monotonic() + timeout
        missing = set(expected)
        while True:
            missing = set(expected) - self.alive(key_expr, timeout=0.5)
            if not missing or time.monotonic() >= deadline:
                return missing
            time.sleep(0.01)

    def wait_gone(self, key_expr: str, timeout: float) -> bool:
        """Query liveliness until no token matches ``key_expr`` (True) or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while self.alive(key_expr, timeout=0.2):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def watch_alive(
        self, key_expr: str, on_change: Callable[[str, bool], None], *, history: bool = True
    ) -> None:
        """Call ``on_change(key, alive)`` when a token matching ``key_expr`` appears or goes.

        With ``history``, tokens alive now are reported first. Runs on a zenoh
        thread: must not block.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        subscriber = self.session.liveliness().declare_subscriber(
            key_expr, on_sample, history=history
        )
        self._keep.append(subscriber)

    def close(self) -> None:
        """Close the session and everything declared on it; safe to call twice."""
        session, self._session = self._session, None
        for box in self._inboxes:
            box.close()
        self._inboxes.clear()
        self._keep.clear()
        if session is not None:
            session.close()


@dataclass
class Counters:
    """What a receiving side got and dropped; safe to update from zenoh threads."""

    received: int = 0
    decoded: int = 0
    dropped_malformed: int = 0
    dropped_version: int = 0
    dropped_unknown_sender: int = 0
    dropped_unexpected_kind: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(self, name: str, n: int = 1) -> None:
        """Add ``n`` to the counter called ``name``."""
        with self._lock:
            setattr(self, name, getattr(self, name) + n)

    def snapshot(self) -> dict[str, int]:
        """A consistent copy of every counter."""
        with self._lock:
            return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "_lock"}

    @property
    def dropped(self) -> int:
        """Every payload dropped so far (read by a robot each tick: no snapshot)."""
        with self._lock:
            return sum(getattr(self, name) for name in _DROPPED)


_DROPPED = tuple(f.name for f in fields(Counters) if f.name.startswith("dropped_"))


def decoding(
    on_message: Callable[[Any], Any],
    counters: Counters,
    *,
    senders: Collection[int] | None = None,
    kinds: tuple[type, ...] | None = None,
    accept: Callable[[Any], bool] | None = None,
) -> Callable[[bytes], Any]:
    """Wrap a typed callback into a bytes callback for :meth:`Node.subscribe`.

    Decodes each payload; counts and drops it if it is malformed, of another
    version, from a sender outside ``senders`` (None: anyone; the world is
    :data:`messages.WORLD`), not an instance of ``kinds`` (None: any) or refused by
    ``accept(msg)`` (counted as malformed: e.g. a Report whose link states do not fit
    its sender). Otherwise calls ``on_message(msg)`` (on the zenoh thread when given
    to :meth:`Node.subscribe`) and returns what it returns; a dropped payload returns
    None.
    """

    def on_bytes(data: bytes) -> Any:
        counters.add("received")
        try:
            msg = messages.decode(data)
        except messages.WrongVersion:
            counters.add("dropped_version")
            return
        except messages.MessageError:
            counters.add("dropped_malformed")
            return
        if kinds is not None and not isinstance(msg, kinds):
            counters.add("dropped_unexpected_kind")
            return
        if senders is not None and messages.sender_of(msg) not in senders:
            counters.add("dropped_unknown_sender")
            return
        if accept is not None and not accept(msg):
            counters.add("dropped_malformed")
            return
        counters.add("decoded")
        return on_message(msg)

    return on_bytes
