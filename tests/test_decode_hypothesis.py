"""Property-based tests of the wire decoder (:func:`swarmrt.messages.decode`).

1. For any bytes, and for any msgpack-encodable structure (including ones shaped like our
   messages but with wrong types, versions, sizes or numbers), ``decode`` either returns a
   message or raises :class:`BadMessage` — never anything else (a process that called it would
   crash).
2. Every valid message of every kind decodes to exactly what was sent: ids, ticks and strings
   equal, every float bit-identical (``-0.0`` included), whatever ``expect_kind`` says when it
   names the right kind.
"""

from __future__ import annotations

import math
import struct

import msgpack
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt import messages
from swarmrt.messages import MAX_ABS, MAX_BYTES, SCHEMA_VERSION, BadMessage

KINDS = ("estimate", "cmd", "pose", "clock", "event", "stats")
SETTINGS = settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _decode_or_bad(payload, expect_kind=None):
    """decode(), with BadMessage as the only exception allowed through as a value."""
    try:
        return messages.decode(payload, expect_kind)
    except BadMessage as exc:
        return exc


# -- arbitrary input ----------------------------------------------------------------------------

scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**63), max_value=2**64 - 1)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=80)
    | st.binary(max_size=80)
)
structures = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=8)
        | st.dictionaries(st.text(max_size=12) | st.binary(max_size=4), inner, max_size=8)
    ),
    max_leaves=16,
)
# shaped like a message, so that the per-kind checks are reached with wrong field values
field_values = structures | st.lists(
    st.floats(allow_nan=True, allow_infinity=True)
    | st.integers(-(2**63), 2**64 - 1)
    | st.booleans(),
    max_size=7,
)
message_like = st.fixed_dictionaries(
    {
        "v": st.sampled_from([SCHEMA_VERSION, 0, 2, True, 1.0, "1", None]) | structures,
        "kind": st.sampled_from(KINDS) | structures,
    },
    optional={
        name: field_values
        for name in (
            "id",
            "k",
            "t",
            "z",
            "u",
            "pose",
            "diag",
            "live",
            "what",
            "robot",
            "detail",
            "counters",
        )
    },
)


@SETTINGS
@given(st.binary(max_size=2048), st.sampled_from([None, *KINDS]))
def test_arbitrary_bytes_raise_only_badmessage(payload, expect_kind):
    out = _decode_or_bad(payload, expect_kind)
    assert isinstance(out, dict | BadMessage)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    structures | message_like,
    st.sampled_from([None, *KINDS]),
    st.sampled_from([bytes, bytearray, memoryview]),
)
def test_arbitrary_msgpack_raises_only_badmessage(obj, expect_kind, wrap):
    payload = msgpack.packb(obj, use_bin_type=True)
    out = _decode_or_bad(wrap(payload), expect_kind)
    assert isinstance(out, dict | BadMessage)
    if isinstance(out, dict):
        assert obj["v"] == SCHEMA_VERSION and type(obj["v"]) is int
        assert out["kind"] == obj["kind"] and (expect_kind is None or expect_kind == out["kind"])


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=1, max_size=64), st.integers(1, 4096))
def test_oversized_and_truncated_payloads_are_bad(tail, extra):
    valid = messages.estimate("R1", 3, (1.0, 2.0, 3.0, 4.0, 5.0))
    assert isinstance(_decode_or_bad(valid + tail), BadMessage)  # trailing bytes
    for cut in range(len(valid)):
        assert isinstance(_decode_or_bad(valid[:cut]), BadMessage)  # every proper prefix
    big = msgpack.packb(
        {"v": 1, "kind": "stats", "id": "R1", "counters": {"pad": b"x" * (MAX_BYTES + extra)}}
    )
    assert len(big) > MAX_BYTES
    assert str(_decode_or_bad(big)) == "oversized payload"


# -- round trips --------------------------------------------------------------------------------

finite = st.floats(min_value=-MAX_ABS, max_value=MAX_ABS, allow_nan=False, allow_infinity=False)
ids = st.text(min_size=1, max_size=64)
ticks = st.integers(min_value=-1, max_value=2**53 - 1)


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _same(a, b) -> bool:
    """Equal, with floats compared bit for bit (and a tuple equal to the list it came from)."""
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, float) and isinstance(b, float) and _bits(a) == _bits(b)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return type(a) is type(b) and a == b


json_like = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | finite | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)

valid_messages = st.one_of(
    st.builds(
        lambda i, k, z: {"kind": "estimate", "id": i, "k": k, "z": z},
        ids,
        ticks,
        st.lists(finite, min_size=5, max_size=5),
    ),
    st.builds(
        lambda i, k, u, d: {"kind": "cmd", "id": i, "k": k, "u": u, "diag": d},
        ids,
        ticks,
        st.lists(finite, min_size=2, max_size=2),
        st.dictionaries(ids, finite, max_size=64),
    ),
    st.builds(
        lambda i, k, t, p: {"kind": "pose", "id": i, "k": k, "t": t, "pose": p},
        ids,
        ticks,
        finite,
        st.lists(finite, min_size=3, max_size=3),
    ),
    st.builds(
        lambda k, t, live: {"kind": "clock", "k": k, "t": t, "live": live},
        ticks,
        finite,
        st.lists(ids, max_size=50),
    ),
    st.builds(
        lambda t, w, r, d: {"kind": "event", "t": t, "what": w, "robot": r, "detail": d},
        finite,
        ids,
        st.none() | ids,
        st.dictionaries(st.text(max_size=8), json_like, max_size=6),
    ),
    st.builds(
        lambda i, c: {"kind": "stats", "id": i, "counters": c},
        ids,
        st.dictionaries(st.text(max_size=8), json_like, max_size=8),
    ),
)


@SETTINGS
@given(valid_messages, st.booleans())
def test_every_valid_message_round_trips_exactly(msg, name_kind):
    payload = messages.encode({"v": SCHEMA_VERSION, **msg})
    if len(payload) > MAX_BYTES:  # (cannot happen with these sizes; stated, not assumed)
        return
    out = messages.decode(payload, msg["kind"] if name_kind else None)
    assert _same(out, msg), (out, msg)


@SETTINGS
@given(ids, ticks, st.lists(finite, min_size=5, max_size=5), finite)
def test_builders_round_trip_bit_for_bit(rid, k, z, t):
    e = messages.decode(messages.estimate(rid, k, z), "estimate")
    assert e["id"] == rid and e["k"] == k and [_bits(x) for x in e["z"]] == [_bits(x) for x in z]
    c = messages.decode(messages.cmd(rid, k, z[:2], {"S": t}), "cmd")
    assert [_bits(x) for x in c["u"]] == [_bits(x) for x in z[:2]] and _bits(
        c["diag"]["S"]
    ) == _bits(t)
    p = messages.decode(messages.pose(rid, k, t, z[:3]), "pose")
    assert _bits(p["t"]) == _bits(t) and [_bits(x) for x in p["pose"]] == [_bits(x) for x in z[:3]]


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(["z", "u", "pose", "t"]),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -2e12]),
)
def test_non_finite_and_absurd_numbers_are_bad(field, bad):
    base = {
        "z": {"v": 1, "kind": "estimate", "id": "R1", "k": 0, "z": [0.0] * 5},
        "u": {"v": 1, "kind": "cmd", "id": "R1", "k": 0, "u": [0.0, 0.0], "diag": {}},
        "pose": {"v": 1, "kind": "pose", "id": "R1", "k": 0, "t": 0.0, "pose": [0.0] * 3},
        "t": {"v": 1, "kind": "clock", "k": 0, "t": 0.0, "live": []},
    }[field]
    msg = dict(base)
    msg[field] = bad if field == "t" else [bad, *base[field][1:]]
    assert isinstance(_decode_or_bad(messages.encode(msg)), BadMessage)
