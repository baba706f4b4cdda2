"""Property tests for swarm.messages: exact round trips, and only MessageError on bad input."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm import messages as m

finite = st.floats(allow_nan=False, allow_infinity=False)
ticks = st.integers(0, 2**32 - 1)
ids = st.integers(-(2**15), 2**15 - 1)

u32 = st.integers(0, 2**32 - 1)
stamps = st.integers(0, 2**64 - 1)
readings = st.builds(m.Reading, ids, finite, finite, finite, st.booleans(), *[finite] * 4,
                     stamps)
link_states = st.builds(m.LinkState, st.integers(-(2**31), 2**31 - 1), u32, u32, u32, u32,
                        finite)
sensors = st.builds(
    m.Sensor, ticks, ids, finite, finite, finite, st.lists(readings, max_size=20).map(tuple),
    stamps
)
reports = st.builds(m.Report, ticks, ids, *[finite] * 11, u32, stamps,
                    st.lists(link_states, max_size=8).map(tuple))
controls = st.builds(m.Control, ticks, st.integers(0, 255))
any_message = st.one_of(sensors, reports, controls)


@given(any_message)
def test_round_trip_is_exact(msg: m.Message) -> None:
    assert m.decode(m.encode(msg)) == msg


@given(any_message)
def test_header_carries_version_and_sender(msg: m.Message) -> None:
    version, _kind, tick, sender = struct.unpack_from("<BBIh", m.encode(msg))
    assert (version, tick, sender) == (m.VERSION, msg.tick, m.sender_of(msg))


def test_nan_travels() -> None:
    nan = float("nan")
    msg = m.Sensor(7, 2, 0.5, nan, nan, (m.Reading(m.REFERENCE, nan, 1.0, -2.0),))
    out = m.decode(m.encode(msg))
    assert isinstance(out, m.Sensor)
    assert math.isnan(out.v_d) and math.isnan(out.omega_d)
    assert math.isnan(out.neighbors[0].rel_x)
    assert (out.tick, out.robot, out.heading) == (7, 2, 0.5)


def test_sensor_of_six_neighbours_is_under_500_bytes() -> None:
    """Readings with the relayed broadcasts: 67 bytes each, well under zenoh's ~3 KB
    shared-memory threshold (DEPENDENCIES.md)."""
    msg = m.Sensor(0, 0, 0.0, 0.0, 0.0, tuple(m.Reading(j, 0.0, 0.0, 0.0) for j in range(6)))
    assert len(m.encode(msg)) == 8 + 36 + 6 * 67


# Random bytes, and random bytes behind a plausible version and kind.
plausible = st.tuples(st.integers(1, 4), st.binary(max_size=300)).map(
    lambda kind_rest: bytes([m.VERSION, kind_rest[0]]) + kind_rest[1]
)


@given(st.one_of(st.binary(max_size=300), plausible))
def test_random_bytes_raise_only_message_error(data: bytes) -> None:
    try:
        msg = m.decode(data)
    except m.MessageError:
        return
    assert m.encode(msg) == data  # canonical: only encode's output decodes


@given(any_message, st.data())
def test_truncations_raise(msg: m.Message, data: st.DataObject) -> None:
    raw = m.encode(msg)
    cut = data.draw(st.integers(0, len(raw) - 1))
    with pytest.raises(m.MessageError):
        m.decode(raw[:cut])


@given(any_message, st.binary(min_size=1, max_size=30))
def test_trailing_bytes_raise(msg: m.Message, extra: bytes) -> None:
    raw = m.encode(msg) + extra
    with pytest.raises(m.MessageError):
        m.decode(raw)


@given(any_message, st.integers(0, 255).filter(lambda v: v != m.VERSION))
def test_wrong_version_raises(msg: m.Message, version: int) -> None:
    raw = bytes([version]) + m.encode(msg)[1:]
    with pytest.raises(m.WrongVersion):
        m.decode(raw)


@given(any_message, st.integers(0, 255).filter(lambda k: k not in (1, 2, 3, 4)))
def test_unknown_kind_raises(msg: m.Message, kind: int) -> None:
    raw = bytearray(m.encode(msg))
    raw[1] = kind
    with pytest.raises(m.MessageError):
        m.decode(bytes(raw))


def test_sensor_count_must_match_length() -> None:
    raw = bytearray(m.encode(m.Sensor(1, 0, 0.0, 0.0, 0.0, (m.Reading(1, 0.0, 0.0, 0.0),))))
    count_at = 8 + 34  # header, then robot + three floats + stamp
    for count in (0, 2, 65535):
        struct.pack_into("<H", raw, count_at, count)
        with pytest.raises(m.MessageError):
            m.decode(bytes(raw))


def test_report_link_count_must_match_length() -> None:
    state = m.LinkState(3, 10, 6, 3, 1, float("nan"))
    raw = bytearray(m.encode(m.Report(1, 2, *[0.0] * 11, 0, 0, (state,))))
    count_at = 8 + 11 * 8 + 4 + 8  # header, floats, dropped, stamp
    assert struct.unpack_from("<H", raw, count_at) == (1,)
    for count in (0, 2, 65535):
        struct.pack_into("<H", raw, count_at, count)
        with pytest.raises(m.MessageError):
            m.decode(bytes(raw))


def test_world_messages_must_come_from_world() -> None:
    raw = bytearray(m.encode(m.Control(3, m.STOP)))
    struct.pack_into("<h", raw, 6, 4)
    with pytest.raises(m.MessageError):
        m.decode(bytes(raw))


@pytest.mark.parametrize(
    "msg",
    [
        m.Control(-1, m.STOP),
        m.Control(0, 256),
        m.Report(0, 2**15, *[0.0] * 11),
        m.Report(2**32, 0, *[0.0] * 11),
        m.Report(0, 0, *[0.0] * 11, -1),
    ],
)
def test_out_of_range_fields_do_not_encode(msg: m.Message) -> None:
    with pytest.raises(m.MessageError):
        m.encode(msg)


def test_message_error_is_a_value_error() -> None:
    assert issubclass(m.MessageError, ValueError)
    assert issubclass(m.WrongVersion, m.MessageError)


def test_odd_inputs_raise_message_error() -> None:
    with pytest.raises(m.MessageError):
        m.encode(m.Sensor(0, 0, 0.0, 0.0, 0.0, ((1, 2.0, 3.0, 4.0, False),)))  # not Readings
    with pytest.raises(m.MessageError):
        m.decode("not bytes at all")  # type: ignore[arg-type]


def test_a_report_refused_by_accept_is_counted_as_malformed() -> None:
    """The world accepts a Report only with 0 link states or one per in-edge of its
    sender; anything else is dropped and counted, never handed on (it would not fit)."""
    from swarm.transport import Counters, decoding

    got, counters = [], Counters()
    on_bytes = decoding(got.append, counters, senders={2}, kinds=(m.Report,),
                        accept=lambda r: len(r.links) in (0, 1))
    state = m.LinkState(0, 1, 1, 0, 0, float("nan"))
    for links in ((), (state,), (state, state)):
        on_bytes(m.encode(m.Report(5, 2, *[0.0] * 11, 0, 0, links)))
    assert [len(r.links) for r in got] == [0, 1]
    snap = counters.snapshot()
    assert (snap["received"], snap["decoded"], snap["dropped_malformed"]) == (3, 2, 1)
