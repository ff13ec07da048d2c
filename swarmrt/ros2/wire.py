"""rmw_zenoh's wire conventions, as ros2/rmw_zenoh ``docs/design.md`` states them.

* **Topic keys** — ``<domain_id>/<fully qualified name>/<DDS type name>/<type hash>``, e.g.
  ``0/R1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0f…``. Humble's rmw_zenoh
  puts ``TypeHashNotSupported`` where the hash goes (Humble's rosidl has no type hashes).
  zenoh-bridge-ros2dds's style (``key_style="ros2dds"``) is the bare topic, ``R1/cmd_vel``.
* **Payload** — the message's CDR (with its 4-byte encapsulation header).
* **Attachment** (every put of a publisher) — 33 bytes: sequence number (int64 LE, 1, 2, 3, …
  per publisher), source timestamp (int64 LE, ns since the UNIX epoch), GID length (1 byte,
  16), GID (16 bytes). The ros2dds style has no attachment.
* **Graph** — liveliness tokens in the hermetic namespace ``@ros2_lv``:
  ``@ros2_lv/<domain>/<zid>/<node_id>/<node_id>/NN/<enclave>/<namespace>/<node>`` for a node and
  ``@ros2_lv/<domain>/<zid>/<node_id>/<entity_id>/MP|MS/<enclave>/<namespace>/<node>/<topic>/``
  ``<DDS type name>/<type hash>/<qos>`` for its publishers and subscriptions, where names are
  *mangled* (``/`` → ``%``; an empty enclave or namespace is ``%``). ``ros2 topic list`` and
  ``ros2 node list`` are built from these tokens. The QoS chunk is rmw_zenoh's compact form
  (``qos_to_keyexpr``): fields equal to rmw_zenoh's defaults are left empty, so a default
  reliable, volatile, keep-last publisher of depth 10 is ``::,10:,:,:,,``.

The GID of a publisher: 16 bytes of the SHA-256 of its liveliness token's key (unique per
publisher, as the key names the session and the entity). rmw_zenoh derives its own GIDs with
another hash; ROS 2 only compares GIDs for equality, so any 16 unique bytes serve.
"""

from __future__ import annotations

import hashlib
import re
import struct
import time
from dataclasses import dataclass, field
from typing import Literal

from swarmrt.ros2 import messages as rmsg

ADMIN_SPACE = "@ros2_lv"
TYPE_HASH_NOT_SUPPORTED = "TypeHashNotSupported"
KEY_STYLES = ("rmw_zenoh", "ros2dds")
KeyStyle = Literal["rmw_zenoh", "ros2dds"]
ATTACHMENT_LEN = 33
GID_LEN = 16
DEFAULT_QOS = "::,10:,:,:,,"  # reliable, volatile, keep last 10 (rmw_zenoh's qos_to_keyexpr)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")  # one token of a ROS 2 name


def check_name(token: str, what: str = "name") -> str:
    """``token`` if it is a valid token of a ROS 2 name (letters, digits, ``_``; not starting
    with a digit), else ValueError with a one-line message."""
    if not _NAME.match(token):
        raise ValueError(f"{what} {token!r} is not a valid ROS 2 name token (letters, digits and "
                         "'_', not starting with a digit)")
    return token


def fully_qualified(topic: str) -> str:
    """``/a/b`` for ``a/b`` or ``/a/b`` (each token checked)."""
    parts = topic.strip("/").split("/")
    for p in parts:
        check_name(p, f"topic {topic!r}: token")
    return "/" + "/".join(parts)


def mangle(name: str) -> str:
    """rmw_zenoh's mangling: every ``/`` becomes ``%``; an empty name (or ``/``) is ``%``."""
    return name.replace("/", "%") if name.strip("/") else "%"


def key_hash(store, typename: str, distro: str) -> str:
    """The type-hash chunk of keys and tokens: the RIHS01 hash, or Humble's placeholder."""
    return TYPE_HASH_NOT_SUPPORTED if distro == "humble" else rmsg.type_hash(store, typename)


def topic_key(store, topic: str, typename: str, *, domain: int = 0, distro: str = "jazzy",
              style: KeyStyle = "rmw_zenoh") -> str:
    """The Zenoh key a ROS 2 publisher of ``typename`` on ``topic`` puts on."""
    fq = fully_qualified(topic)[1:]
    if style == "ros2dds":
        return fq
    if style != "rmw_zenoh":
        raise ValueError(f"key style {style!r}: use {' or '.join(KEY_STYLES)}")
    return (f"{int(domain)}/{fq}/{rmsg.dds_type_name(typename)}/"
            f"{key_hash(store, typename, distro)}")


def node_token(domain: int, zid: str, node_id: int, node: str, namespace: str = "/",
               enclave: str = "/") -> str:
    check_name(node, "node name")
    return (f"{ADMIN_SPACE}/{int(domain)}/{zid}/{node_id}/{node_id}/NN/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}")


def entity_token(kind: Literal["MP", "MS"], domain: int, zid: str, node_id: int, entity_id: int,
                 node: str, topic: str, dds_type: str, type_hash: str, qos: str = DEFAULT_QOS,
                 namespace: str = "/", enclave: str = "/") -> str:
    check_name(node, "node name")
    return (f"{ADMIN_SPACE}/{int(domain)}/{zid}/{node_id}/{entity_id}/{kind}/{mangle(enclave)}/"
            f"{mangle(namespace)}/{node}/{mangle(fully_qualified(topic))}/{dds_type}/"
            f"{type_hash}/{qos}")


def gid_of(token_key: str) -> bytes:
    return hashlib.sha256(token_key.encode()).digest()[:GID_LEN]


def attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's 33-byte attachment of a put."""
    if len(gid) != GID_LEN:
        raise ValueError(f"a GID has {GID_LEN} bytes, not {len(gid)}")
    return struct.pack("<qqB", seq, stamp_ns, GID_LEN) + gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, GID) of an attachment; ValueError if malformed."""
    if len(data) != ATTACHMENT_LEN or data[16] != GID_LEN:
        raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes)")
    seq, stamp = struct.unpack_from("<qq", data)
    return seq, stamp, bytes(data[17:])


@dataclass
class Node:
    """One ROS 2 node on a Zenoh session: its token, and publishers/subscriptions under it
    (entity ids 1, 2, …, node id 0 — one node per session, as an rmw_zenoh context with one
    node). ``style="ros2dds"``: no tokens, no attachments."""

    session: object
    name: str
    store: object
    domain: int = 0
    distro: str = "jazzy"
    style: KeyStyle = "rmw_zenoh"
    namespace: str = "/"
    zid: str = ""
    tokens: list = field(default_factory=list)
    _next_entity: int = 1

    def __post_init__(self) -> None:
        rmsg.typestore(self.distro)  # an unknown distro: one-line ValueError
        if self.style not in KEY_STYLES:
            raise ValueError(f"key style {self.style!r}: use {' or '.join(KEY_STYLES)}")
        self.zid = str(self.session.info.zid())  # type: ignore[attr-defined]
        self.node_key = node_token(self.domain, self.zid, 0, self.name, self.namespace)
        if self.style == "rmw_zenoh":
            self._token(self.node_key)

    def _token(self, key: str):
        tok = self.session.liveliness().declare_token(key)  # type: ignore[attr-defined]
        self.tokens.append(tok)
        return tok

    def _entity(self, kind: Literal["MP", "MS"], topic: str, typename: str) -> str:
        eid, self._next_entity = self._next_entity, self._next_entity + 1
        return entity_token(kind, self.domain, self.zid, 0, eid, self.name, topic,
                            rmsg.dds_type_name(typename),
                            key_hash(self.store, typename, self.distro), namespace=self.namespace)

    def key(self, topic: str, typename: str) -> str:
        return topic_key(self.store, topic, typename, domain=self.domain, distro=self.distro,
                         style=self.style)

    def publisher(self, topic: str, typename: str) -> Publisher:
        token = self._entity("MP", topic, typename)
        if self.style == "rmw_zenoh":
            self._token(token)
        pub = self.session.declare_publisher(self.key(topic, typename))  # type: ignore[attr-defined]
        return Publisher(pub, self.store, gid_of(token), self.style == "rmw_zenoh", topic)

    def subscription(self, topic: str, typename: str, callback):
        """A subscriber on the topic's key (its MS token declared), ``callback(sample)``."""
        token = self._entity("MS", topic, typename)
        if self.style == "rmw_zenoh":
            self._token(token)
        return self.session.declare_subscriber(self.key(topic, typename), callback)  # type: ignore[attr-defined]

    def close(self) -> None:
        """Undeclare every token (the node leaves the ROS 2 graph)."""
        for tok in self.tokens:
            tok.undeclare()
        self.tokens.clear()


class Publisher:
    """A declared Zenoh publisher that puts CDR with rmw_zenoh's attachment."""

    __slots__ = ("_att", "_pub", "gid", "seq", "store", "topic")

    def __init__(self, pub, store, gid: bytes, with_attachment: bool, topic: str):
        self._pub, self.store, self.gid, self._att, self.topic = (pub, store, gid,
                                                                  with_attachment, topic)
        self.seq = 0

    def publish(self, msg) -> None:
        self.put_cdr(rmsg.cdr(self.store, msg))

    def put_cdr(self, data: bytes) -> None:
        self.seq += 1
        if self._att:
            self._pub.put(data, attachment=attachment(self.seq, time.time_ns(), self.gid))
        else:
            self._pub.put(data)

    def undeclare(self) -> None:
        self._pub.undeclare()
