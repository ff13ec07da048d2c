"""Wire messages: msgpack maps with an explicit schema version, decoded defensively.

Every message is a msgpack map with ``"v": SCHEMA_VERSION`` and a ``"kind"``. A message of
another version, of the wrong shape, with non-finite or absurd numbers, or larger than
:data:`MAX_BYTES` is rejected by :func:`decode` with :class:`BadMessage`; hosts count it as
dropped and carry on — a bad message never crashes a process.

Kinds (schema 1):

* ``estimate`` — ``{v, kind, id, k, z: [5 floats]}``: robot ``id`` published ``z`` at tick k
  (followers: their leader estimate for tick k+1; the leader: its own state at k).
* ``cmd`` — ``{v, kind, id, k, u: [v, ω], diag: {name: float}}``: robot's command at tick k.
* ``pose`` — ``{v, kind, id, k, t, pose: [x, y, θ]}``: the plant's true pose of robot ``id`` at k.
* ``clock`` — ``{v, kind, k, t, live: [ids]}``: the plant started tick k.
* ``event`` — ``{v, kind, t, what, robot, detail}``: supervisor/fault events.
* ``stats`` — ``{v, kind, id, counters: {…}}``: a process's counters.
* ``batch`` — ``{v, kind, host, items: [pose | estimate | cmd maps, each with its kind]}``: the
  messages of several robots of one host process (``[runtime] robots_per_process`` > 1), each
  item checked as its kind is; one bad item drops the whole batch.
"""

from __future__ import annotations

from typing import Any

import msgpack

SCHEMA_VERSION = 1
MAX_BYTES = 64 * 1024
MAX_ABS = 1e12  # larger magnitudes are treated as corrupt


class BadMessage(ValueError):
    """The payload is not a valid message of this schema."""


def encode(msg: dict[str, Any]) -> bytes:
    return msgpack.packb(msg, use_bin_type=True)


def _floats(value: Any, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise BadMessage(f"{what} must be {n} numbers")
    out = []
    for x in value:
        if type(x) is not float:  # msgpack floats skip the type checks (the hot path)
            if isinstance(x, bool) or not isinstance(x, int | float):
                raise BadMessage(f"{what} must hold numbers")
            x = float(x)
        if not -MAX_ABS <= x <= MAX_ABS:  # False for NaN and ±inf too
            raise BadMessage(f"{what} holds a non-finite or absurd number")
        out.append(x)
    return tuple(out)


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not (-1 <= value < 2**53):
        raise BadMessage(f"{what} must be an integer tick")
    return value


def _str(value: Any, what: str) -> str:
    if not isinstance(value, str) or not (0 < len(value) <= 64):
        raise BadMessage(f"{what} must be a short string")
    return value


def decode(payload: bytes | bytearray | memoryview,
           expect_kind: str | None = None) -> dict[str, Any]:
    """Decode and check one message; raise :class:`BadMessage` on anything unexpected."""
    if len(payload) > MAX_BYTES:
        raise BadMessage("oversized payload")
    try:
        msg = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, max_bin_len=MAX_BYTES,
                              max_str_len=4096, max_array_len=4096, max_map_len=256)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise BadMessage(f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(msg, dict):
        raise BadMessage("not a map")
    if type(msg.get("v")) is not int or msg["v"] != SCHEMA_VERSION:  # not True, not 1.0
        raise BadMessage(f"schema version {msg.get('v')!r} is not {SCHEMA_VERSION}")
    kind = msg.get("kind")
    if not isinstance(kind, str):  # an unhashable kind (a list, a map) must not reach _CHECKS
        raise BadMessage("kind must be a string")
    if expect_kind is not None and kind != expect_kind:
        raise BadMessage(f"kind {kind!r} where {expect_kind!r} was expected")
    check = _CHECKS.get(kind)  # type: ignore[arg-type]
    if check is None:
        raise BadMessage(f"unknown kind {kind!r}")
    return check(msg)


def _check_estimate(m: dict) -> dict:
    return {"kind": "estimate", "id": _str(m.get("id"), "id"), "k": _int(m.get("k"), "k"),
            "z": _floats(m.get("z"), 5, "z")}


def _check_cmd(m: dict) -> dict:
    diag = m.get("diag", {})
    if not isinstance(diag, dict) or len(diag) > 64:
        raise BadMessage("diag must be a small map")
    d: dict[str, float] = {}
    for key, val in diag.items():
        _str(key, "diag key")
        if type(val) is float and -MAX_ABS <= val <= MAX_ABS:  # the hot path, as in _floats
            d[key] = val
        else:
            (d[key],) = _floats([val], 1, f"diag[{key}]")
    return {"kind": "cmd", "id": _str(m.get("id"), "id"), "k": _int(m.get("k"), "k"),
            "u": _floats(m.get("u"), 2, "u"), "diag": d}


def _check_pose(m: dict) -> dict:
    (t,) = _floats([m.get("t")], 1, "t")
    return {"kind": "pose", "id": _str(m.get("id"), "id"), "k": _int(m.get("k"), "k"), "t": t,
            "pose": _floats(m.get("pose"), 3, "pose")}


def _check_clock(m: dict) -> dict:
    (t,) = _floats([m.get("t")], 1, "t")
    live = m.get("live", [])
    if not isinstance(live, list) or len(live) > 4096:
        raise BadMessage("live must be a list of ids")
    return {"kind": "clock", "k": _int(m.get("k"), "k"), "t": t,
            "live": [_str(x, "live id") for x in live]}


def _check_event(m: dict) -> dict:
    (t,) = _floats([m.get("t")], 1, "t")
    detail = m.get("detail", {})
    if not isinstance(detail, dict):
        raise BadMessage("detail must be a map")
    robot = m.get("robot")
    return {"kind": "event", "t": t, "what": _str(m.get("what"), "what"),
            "robot": None if robot is None else _str(robot, "robot"), "detail": detail}


def _check_stats(m: dict) -> dict:
    counters = m.get("counters")
    if not isinstance(counters, dict):
        raise BadMessage("counters must be a map")
    return {"kind": "stats", "id": _str(m.get("id"), "id"), "counters": counters}


BATCH_KINDS = ("pose", "estimate", "cmd")


def _check_batch(m: dict) -> dict:
    items = m.get("items")
    if not isinstance(items, list):
        raise BadMessage("items must be a list of messages")
    out = []
    for it in items:
        if not isinstance(it, dict):
            raise BadMessage("a batch item is not a map")
        kind = it.get("kind")
        if kind not in BATCH_KINDS:  # == on a tuple of str: no hashing of a hostile kind
            raise BadMessage(f"batch item of kind {kind!r}")
        out.append(_CHECKS[kind](it))
    return {"kind": "batch", "host": _str(m.get("host"), "host"), "items": out}


_CHECKS = {
    "batch": _check_batch,
    "estimate": _check_estimate,
    "cmd": _check_cmd,
    "pose": _check_pose,
    "clock": _check_clock,
    "event": _check_event,
    "stats": _check_stats,
}


def estimate(rid: str, k: int, z) -> bytes:
    return encode({"v": SCHEMA_VERSION, "kind": "estimate", "id": rid, "k": k, "z": list(z)})


def cmd(rid: str, k: int, u, diag: dict[str, float]) -> bytes:
    return encode({"v": SCHEMA_VERSION, "kind": "cmd", "id": rid, "k": k, "u": list(u),
                   "diag": diag})


def pose(rid: str, k: int, t: float, p) -> bytes:
    return encode({"v": SCHEMA_VERSION, "kind": "pose", "id": rid, "k": k, "t": t, "pose": list(p)})
