"""Wire messages: small versioned binary structs, one encode/decode pair.

Every message is little-endian and starts with the same 8-byte header::

    version (uint8) | kind (uint8) | tick (uint32) | sender (int16, -1 = world)

followed by a fixed body per kind; ``Sensor`` ends with a variable list of
readings, ``Report`` with one of link states. Floats are float64, so a round trip
is exact; NaN is allowed everywhere a float travels.

The encoding is canonical: ``decode`` accepts exactly the bytes that
``encode`` produces, and raises :class:`MessageError` for anything else.
Messages are NamedTuples: immutable like frozen dataclasses, ~5x cheaper to build,
which counts at thousands of messages per second.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from swarm.errors import SwarmError

VERSION = 3
"""Wire-format version, the first byte of every message."""

WORLD = -1
"""Sender id of the world process."""

REFERENCE = -1
"""``Reading.source`` of the virtual reference robot."""

STOP = 1
"""``Control.code``: stop the run and shut down."""

KIND_SENSOR = 1
KIND_REPORT = 2
KIND_CONTROL = 4

_HEADER = struct.Struct("<BBIh")  # version, kind, tick, sender
_SENSOR = struct.Struct("<hdddQH")  # robot, heading, v_d, omega_d, stamp_ns, count
# source, rel_x, rel_y, rel_heading, held, v, omega, ref_v, ref_omega, sent_ns
_READING = struct.Struct("<hdddBddddQ")
# v, omega, ref_v, ref_omega, telemetry (7), dropped, stamp_ns, count
_REPORT = struct.Struct("<dddddddddddIQH")
_LINK = struct.Struct("<iIIIId")  # age, sent, delivered, lost, duplicates, latency_ms
_CONTROL = struct.Struct("<B")  # code


class MessageError(SwarmError, ValueError):
    """A payload that is not a valid message (or a message that cannot be encoded)."""


class WrongVersion(MessageError):
    """A payload whose version byte is not :data:`VERSION`."""


class Reading(NamedTuple):
    """What robot i measures and hears of one in-neighbour, in robot i's body frame.

    ``source``: neighbour id, or :data:`REFERENCE` for the virtual reference.
    ``rel_x``, ``rel_y``: the neighbour's position in i's body frame (m).
    ``rel_heading``: wrap(theta_j - theta_i) (rad).
    ``held``: the world holds that neighbour at rest (its process missed the barrier);
    its broadcast is then zero.
    ``v``, ``omega``, ``ref_v``, ``ref_omega``: the neighbour's broadcast, relayed by the
    world: the fields of its latest Report (lockstep: of tick k-1; zero before its
    first); for the reference, (v_d, omega_d, v_d, omega_d). ``sent_ns``: wall clock
    when the neighbour sent that Report, in realtime mode; 0 in lockstep.
    """

    source: int
    rel_x: float
    rel_y: float
    rel_heading: float
    held: bool = False
    v: float = 0.0
    omega: float = 0.0
    ref_v: float = 0.0
    ref_omega: float = 0.0
    sent_ns: int = 0


class Sensor(NamedTuple):
    """World -> robot ``robot`` at ``tick``: everything the robot measures.

    ``heading``: the robot's own compass heading (rad, world frame).
    ``v_d``, ``omega_d``: the virtual reference's velocity (m/s, rad/s);
    only meaningful for the leader, NaN otherwise.
    ``stamp_ns``: wall clock (time.time_ns) at sending, in realtime mode; 0 in lockstep.
    """

    tick: int
    robot: int
    heading: float
    v_d: float
    omega_d: float
    neighbors: tuple[Reading, ...] = ()
    stamp_ns: int = 0


class LinkState(NamedTuple):
    """A robot's view of one in-edge (in Config.in_edges order), as it reports it.

    ``age``: ticks since the view it used was stamped, -1 if it has none; ``sent``,
    ``delivered``, ``lost``, ``duplicates``: the channel's counts so far (sent =
    delivered + lost + in flight); ``latency_ms``: measured one-way latency of the last
    delivered message in realtime mode, NaN otherwise.
    """

    age: int
    sent: int
    delivered: int
    lost: int
    duplicates: int
    latency_ms: float


class Report(NamedTuple):
    """Robot ``sender`` -> the world, once per ``tick``.

    One message serves as the robot's command and its broadcast, which the world
    relays to its out-neighbours in their next Sensor (see :class:`Reading`).
    ``v``, ``omega``: the velocity it applies (m/s, rad/s). ``ref_v``, ``ref_omega``:
    its estimate of the reference velocity, for z_source = "reference". ``rho`` (m),
    ``phi``, ``alpha``, ``theta_err`` (rad), ``z``, ``v_bar`` (m/s), ``omega_bar``
    (rad/s): controller telemetry for the log. ``dropped``: incoming messages the robot
    has dropped so far (malformed, foreign, wrong version, misfit). ``stamp_ns``: wall
    clock at sending in realtime mode, 0 in lockstep. ``links``: one
    :class:`LinkState` per in-edge when links are impaired (else empty).
    """

    tick: int
    sender: int
    v: float
    omega: float
    ref_v: float
    ref_omega: float
    rho: float
    phi: float
    alpha: float
    theta_err: float
    z: float
    v_bar: float
    omega_bar: float
    dropped: int = 0
    stamp_ns: int = 0
    links: tuple[LinkState, ...] = ()


class Control(NamedTuple):
    """World -> each robot, on its sensor key: a run-control sentinel, e.g. ``code`` =
    :data:`STOP`."""

    tick: int
    code: int


Message = Sensor | Report | Control


def sender_of(msg: Message) -> int:
    """The sender id a message carries in its header (:data:`WORLD` for the world's)."""
    if isinstance(msg, Report):
        return msg.sender
    return WORLD


def encode(msg: Message) -> bytes:
    """Encode one message to bytes; raise MessageError if a field is out of range."""
    try:
        if isinstance(msg, Sensor):
            parts = [
                _HEADER.pack(VERSION, KIND_SENSOR, msg.tick, WORLD),
                _SENSOR.pack(msg.robot, msg.heading, msg.v_d, msg.omega_d, msg.stamp_ns,
                             len(msg.neighbors)),
            ]
            for r in msg.neighbors:
                if not isinstance(r.held, bool):
                    raise MessageError(f"Reading.held must be a bool, not {r.held!r}")
                parts.append(_READING.pack(*r))
            return b"".join(parts)
        if isinstance(msg, Report):
            head = _HEADER.pack(VERSION, KIND_REPORT, msg.tick, msg.sender)
            body = _REPORT.pack(
                msg.v, msg.omega, msg.ref_v, msg.ref_omega, msg.rho, msg.phi, msg.alpha,
                msg.theta_err, msg.z, msg.v_bar, msg.omega_bar, msg.dropped, msg.stamp_ns,
                len(msg.links),
            )
            return b"".join([head, body, *(_LINK.pack(*s) for s in msg.links)])
        if isinstance(msg, Control):
            return _HEADER.pack(VERSION, KIND_CONTROL, msg.tick, WORLD) + _CONTROL.pack(msg.code)
    except (struct.error, AttributeError, TypeError) as exc:
        raise MessageError(f"cannot encode {msg!r}: {exc}") from exc
    raise MessageError(f"not a message: {type(msg).__name__}")


def decode(data: bytes) -> Message:
    """Decode bytes produced by :func:`encode`; raise MessageError for anything else."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"not bytes: {type(data).__name__}")
    if len(data) < _HEADER.size:
        raise MessageError(f"short message: {len(data)} bytes")
    version, kind, tick, sender = _HEADER.unpack_from(data)
    if version != VERSION:
        raise WrongVersion(f"version {version}, expected {VERSION}")
    body = memoryview(data)[_HEADER.size :]
    if kind == KIND_SENSOR:
        _expect_world(sender, kind)
        if len(body) < _SENSOR.size:
            raise MessageError("short sensor message")
        robot, heading, v_d, omega_d, stamp_ns, count = _SENSOR.unpack_from(body)
        _expect_size(body, _SENSOR.size + count * _READING.size, kind)
        neighbors = []
        for source, rel_x, rel_y, rel_heading, held, *rest in _READING.iter_unpack(
                body[_SENSOR.size :]):
            if held > 1:
                raise MessageError(f"sensor reading: held flag {held}, expected 0 or 1")
            neighbors.append(Reading(source, rel_x, rel_y, rel_heading, bool(held), *rest))
        neighbors = tuple(neighbors)
        return Sensor(tick, robot, heading, v_d, omega_d, neighbors, stamp_ns)
    if kind == KIND_REPORT:
        if len(body) < _REPORT.size:
            raise MessageError("short report message")
        *fields, count = _REPORT.unpack_from(body)
        _expect_size(body, _REPORT.size + count * _LINK.size, kind)
        links = tuple(LinkState(*s) for s in _LINK.iter_unpack(body[_REPORT.size:]))
        return Report(tick, sender, *fields, links)
    if kind == KIND_CONTROL:
        _expect_world(sender, kind)
        _expect_size(body, _CONTROL.size, kind)
        return Control(tick, *_CONTROL.unpack(body))
    raise MessageError(f"unknown kind {kind}")


def _expect_size(body: memoryview, size: int, kind: int) -> None:
    if len(body) != size:
        raise MessageError(f"kind {kind}: body is {len(body)} bytes, expected {size}")


def _expect_world(sender: int, kind: int) -> None:
    if sender != WORLD:
        raise MessageError(f"kind {kind} must come from the world, not sender {sender}")
