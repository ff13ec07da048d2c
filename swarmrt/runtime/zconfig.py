"""Zenoh session configuration for every swarmrt process.

Defaults keep a swarm closed to its machine: explicit endpoints only, multicast scouting off,
listening on loopback only. A user's Zenoh config file (``--zenoh-config``) is the starting
point when given; ``--connect`` / ``--listen`` / ``--mode`` then override its endpoints.

Topology of sessions started by ``swarmrt up``: one router (``swarmrt router``) listens on a
free loopback port; plant, supervisor, robots and monitors are clients of it. ``--mode peer``
instead makes every process a peer that listens on loopback and connects to the given endpoints
(gossip scouting on, so peers find each other through the first one).
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import zenoh

Mode = Literal["client", "peer", "router"]

LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
DEFAULT_LEASE_MS = 1000  # liveliness notices a stopped/partitioned peer after ~this long


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` right now (the caller binds it soon after)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class ZenohOptions:
    """The transport options every swarmrt command accepts.

    mode: this process's Zenoh mode. connect/listen: endpoints such as ``tcp/127.0.0.1:7447``.
    config_file: a Zenoh JSON5 config used as the base. lease_ms: transport lease.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    extra: tuple[tuple[str, str], ...] = field(default=())

    def as_args(self) -> list[str]:
        """Command-line flags that reproduce these options in a child process."""
        args = ["--zmode", self.mode]
        for e in self.connect:
            args += ["--connect", e]
        for e in self.listen:
            args += ["--listen", e]
        if self.config_file is not None:
            args += ["--zenoh-config", str(self.config_file)]
        return args

    def with_mode(self, mode: Mode) -> ZenohOptions:
        return ZenohOptions(mode, self.connect, self.listen, self.config_file, self.lease_ms, self.extra)


def _set(conf: zenoh.Config, key: str, value: object) -> None:
    conf.insert_json5(key, json.dumps(value))


def build_config(opts: ZenohOptions) -> zenoh.Config:
    """A :class:`zenoh.Config` for ``opts`` (see the module docstring for the defaults)."""
    conf = zenoh.Config.from_file(str(opts.config_file)) if opts.config_file else zenoh.Config()
    _set(conf, "mode", opts.mode)
    _set(conf, "scouting/multicast/enabled", False)
    if opts.connect:
        _set(conf, "connect/endpoints", list(opts.connect))
    if opts.listen:
        _set(conf, "listen/endpoints", list(opts.listen))
    elif opts.mode in ("peer", "router") and opts.config_file is None:
        # the default peer listen tcp/[::]:0 binds every interface: keep it on loopback
        _set(conf, "listen/endpoints", [LOOPBACK_ANY_PORT])
    if opts.mode == "client":
        _set(conf, "scouting/gossip/enabled", False)
    _set(conf, "transport/link/tx/lease", int(opts.lease_ms))
    for key, value in opts.extra:
        conf.insert_json5(key, value)
    return conf


def open_session(opts: ZenohOptions) -> zenoh.Session:
    return zenoh.open(build_config(opts))
