"""Zenoh session configuration for every swarmrt process.

Defaults keep a swarm closed to its machine: explicit endpoints only, multicast scouting off,
listening on loopback only. A user's Zenoh config file (``--zenoh-config``) is the starting
point when given; ``--connect`` / ``--listen`` / ``--mode`` then override its endpoints.

Topology of sessions started by ``swarmrt up``: one router (``swarmrt router``) listens on a
free loopback port; plant, supervisor, robots and monitors are clients of it. ``--mode peer``
instead makes every process a peer that listens on loopback and connects to the given endpoints
(gossip scouting on, so peers find each other through the first one).

A client started before its router (roles composed by hand, in any order) retries connecting for
``connect_timeout_s`` (default 10 s) before it fails.

A closed swarm (see :mod:`swarmrt.certs` and :mod:`swarmrt.runtime.acl`):

* **mutual TLS** — ``tls`` (:class:`TlsFiles`: CA, this process's certificate and key) sets
  ``transport/link/tls/{root_ca_certificate, listen_certificate, listen_private_key,
  connect_certificate, connect_private_key}`` and ``enable_mtls = true``; use ``tls/HOST:PORT``
  endpoints. ``secure_dir`` is the shorthand: the files :func:`swarmrt.certs.write_certs`
  wrote, this process's by ``identity`` (robot id, ``plant``, ``supervisor``, ``router``, …).
  A process without a certificate signed by the CA cannot open a link.
* **user/password** — ``user`` + ``password_file`` (a client's credentials,
  ``transport/auth/usrpwd/{user, password}``), ``auth_dictionary`` (the router's file of
  ``user:password`` lines, ``transport/auth/usrpwd/dictionary_file``).
* **access control** — ``access_control`` is a JSON5 file holding Zenoh's ``access_control``
  section (``default_permission = "deny"``, rules per subject by certificate common name or
  username); :func:`swarmrt.runtime.acl.access_control` writes the one of a run. It belongs to the
  router: every message of a client passes the router's checks. With ``secure_dir``, a router
  uses ``<secure_dir>/access_control.json5`` when no file is given.

Every listening endpoint the defaults produce is on loopback (``tcp/127.0.0.1:0``); anything else
must be asked for with ``--listen``.
"""

from __future__ import annotations

import functools
import json
import socket
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import zenoh

Mode = Literal["client", "peer", "router"]

LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
DEFAULT_LEASE_MS = 1000  # real time: liveliness notices a stopped/partitioned peer after ~this long
# Lockstep: a process that is alive but slow (a loaded machine, a swapped process, a GC pause, a
# debugger) must never lose its session: when a lease lapses Zenoh closes the link and what was
# in flight is lost, and lockstep waits for every message. A process that *exits* closes its
# sockets and is noticed at once whatever the lease; a frozen one is the stall timeout's business
# (see swarmrt.runtime.up). Measured with the old 1 s lease: a robot frozen 1.5 s (SIGSTOP) was
# dropped by the router, came back out of step and the run diverged (E_final 75 instead of 0.05).
LOCKSTEP_LEASE_MS = 600_000


def default_lease_ms(clock: str | None) -> int:
    """The lease of a process of a ``clock`` run (None: a router, which serves both)."""
    return DEFAULT_LEASE_MS if clock == "realtime" else LOCKSTEP_LEASE_MS
DEFAULT_CONNECT_TIMEOUT_S = 10.0
ACL_FILE = "access_control.json5"
# Zenoh's own runtime threads in a lockstep run's children (``ZENOH_RUNTIME``, read by Zenoh at
# start-up): one application worker thread, every other runtime handed over to it. A lockstep
# process has at most a few messages in flight and waits for them, so the default thread pools
# only add wake-ups (a hand-over between threads per message). ``swarmrt up --clock lockstep``
# sets it for its children unless ``$ZENOH_RUNTIME`` is already set (docs/benchmarks.md: CPU
# per tick measured with and without). Not in real time: with one thread busy, keep-alives can
# starve and a 1 s lease lapse (the sessions' liveliness tokens were lost once, measured).
LOCKSTEP_ZENOH_RUNTIME = ("(app:(worker_threads:1),net:(handover:app),rx:(handover:app),"
                          "tx:(handover:app),acc:(handover:app))")


def child_env(env: dict[str, str], clock: str | None) -> dict[str, str]:
    """``env`` for a child process of a ``clock`` run: the lockstep Zenoh runtime added unless
    the caller chose one (``$ZENOH_RUNTIME``; an empty value keeps Zenoh's defaults)."""
    if clock == "lockstep" and "ZENOH_RUNTIME" not in env:
        env = dict(env, ZENOH_RUNTIME=LOCKSTEP_ZENOH_RUNTIME)
    elif env.get("ZENOH_RUNTIME") == "":
        env = {k: v for k, v in env.items() if k != "ZENOH_RUNTIME"}
    return env


@dataclass(frozen=True)
class TlsFiles:
    """Mutual TLS material of one process: the CA that signs every certificate of the swarm,
    this process's certificate (PEM) and its private key (PEM, PKCS#8)."""

    ca: Path
    cert: Path
    key: Path

    @classmethod
    def from_dir(cls, secure_dir: Path, identity: str) -> TlsFiles:
        """The files :func:`swarmrt.certs.write_certs` wrote for process ``identity``."""
        from swarmrt.certs import CA_CERT, cert_path, key_path

        d = Path(secure_dir)
        return cls(d / CA_CERT, cert_path(d, identity), key_path(d, identity))

    def check(self) -> None:
        """Raise FileNotFoundError naming the first missing file."""
        for what, path in (("CA certificate", self.ca), ("certificate", self.cert),
                           ("private key", self.key)):
            if not Path(path).is_file():
                raise FileNotFoundError(f"TLS {what} {path} not found (make them with "
                                        "`swarmrt certs DIR --robots …`)")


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
    connect_timeout_s: how long a client retries reaching its endpoints (0: fail at once).
    tls / secure_dir + identity / user, password_file / auth_dictionary / access_control: the
    closed-swarm options of the module docstring.
    """

    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    lease_ms: int = DEFAULT_LEASE_MS
    extra: tuple[tuple[str, str], ...] = field(default=())
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
    tls: TlsFiles | None = None
    secure_dir: Path | None = None
    identity: str | None = None
    user: str | None = None
    password_file: Path | None = None
    auth_dictionary: Path | None = None
    access_control: Path | None = None

    def as_args(self) -> list[str]:
        """Command-line flags that reproduce these options in a child process (the identity is
        the child's own: with ``secure_dir`` each child picks its certificate by its role)."""
        args = ["--zmode", self.mode]
        for e in self.connect:
            args += ["--connect", e]
        for e in self.listen:
            args += ["--listen", e]
        if self.config_file is not None:
            args += ["--zenoh-config", str(self.config_file)]
        if self.lease_ms != DEFAULT_LEASE_MS:
            args += ["--lease-ms", str(int(self.lease_ms))]
        if self.connect_timeout_s != DEFAULT_CONNECT_TIMEOUT_S:
            args += ["--connect-timeout", repr(self.connect_timeout_s)]
        if self.secure_dir is not None:
            args += ["--secure", str(self.secure_dir)]
        elif self.tls is not None:
            args += ["--tls-ca", str(self.tls.ca), "--tls-cert", str(self.tls.cert),
                     "--tls-key", str(self.tls.key)]
        if self.user is not None:
            args += ["--user", self.user]
        if self.password_file is not None:
            args += ["--password-file", str(self.password_file)]
        if self.auth_dictionary is not None:
            args += ["--auth-dictionary", str(self.auth_dictionary)]
        if self.access_control is not None:
            args += ["--access-control", str(self.access_control)]
        return args

    def with_mode(self, mode: Mode) -> ZenohOptions:
        return replace(self, mode=mode)

    def tls_files(self) -> TlsFiles | None:
        """The TLS material in force: ``tls``, else the ``identity``'s files in ``secure_dir``."""
        if self.tls is not None:
            return self.tls
        if self.secure_dir is not None:
            if not self.identity:
                raise ValueError("secure_dir needs the identity of the process (whose certificate)")
            return TlsFiles.from_dir(self.secure_dir, self.identity)
        return None

    def access_control_file(self) -> Path | None:
        """The router's access-control file: ``access_control``, else the one in ``secure_dir``."""
        if self.access_control is not None:
            return self.access_control
        if self.secure_dir is not None and self.mode == "router":
            return Path(self.secure_dir) / ACL_FILE
        return None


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
    if opts.mode == "peer" and opts.config_file is None:
        # peers find each other through the endpoints they connect to (multicast stays off)
        _set(conf, "scouting/gossip/enabled", True)
    if opts.mode == "client":
        _set(conf, "scouting/gossip/enabled", False)
        if opts.connect_timeout_s > 0:
            _set(conf, "connect/timeout_ms", int(opts.connect_timeout_s * 1000))
            _set(conf, "connect/retry", {"period_init_ms": 100, "period_max_ms": 1000,
                                         "period_increase_factor": 2})
    _set(conf, "transport/link/tx/lease", int(opts.lease_ms))
    # every sample carries its publisher's HLC timestamp (wall clock): receivers measure one-way
    # latency per link (robot stats: links[…]["wall_latency_ms"])
    _set(conf, "timestamping/enabled", True)
    tls = opts.tls_files()
    if tls is not None:
        tls.check()
        _set(conf, "transport/link/tls", {
            "root_ca_certificate": str(tls.ca),
            "listen_certificate": str(tls.cert),
            "listen_private_key": str(tls.key),
            "connect_certificate": str(tls.cert),
            "connect_private_key": str(tls.key),
            "enable_mtls": True,
        })
    if opts.user is not None:
        _set(conf, "transport/auth/usrpwd/user", opts.user)
        if opts.password_file is None:
            raise ValueError("--user needs --password-file (never a password on a command line)")
        _set(conf, "transport/auth/usrpwd/password",
             Path(opts.password_file).read_text().strip())
    if opts.auth_dictionary is not None:
        if not Path(opts.auth_dictionary).is_file():
            raise FileNotFoundError(f"auth dictionary {opts.auth_dictionary} not found")
        _set(conf, "transport/auth/usrpwd/dictionary_file", str(opts.auth_dictionary))
    acl = opts.access_control_file()
    if acl is not None:
        if not Path(acl).is_file():
            raise FileNotFoundError(f"access-control file {acl} not found (write it with "
                                    "`swarmrt certs DIR --topology FILE`)")
        conf.insert_json5("access_control", Path(acl).read_text())
    for key, value in opts.extra:
        conf.insert_json5(key, value)
    return conf


def direct(callback, on_error=None):
    """``callback`` run on the Zenoh thread that received the sample, not handed to a Python
    thread of its own (zenoh-python's default): one thread wake-up less per message. The
    callback holds up that Zenoh thread while it runs.

    An exception escaping ``callback`` would only be printed by zenoh-python and the process
    would go on without the work it did: ``on_error(exc)`` is called instead (hosts stop and
    exit non-zero, as they would if their main thread had raised)."""
    if on_error is None:
        return zenoh.handlers.Callback(callback, indirect=False)

    def guarded(sample) -> None:
        try:
            callback(sample)
        except Exception as exc:  # reported by on_error, never swallowed
            on_error(exc)

    return zenoh.handlers.Callback(guarded, indirect=False)


def report_failure(who: str, stop, failures: list):
    """An ``on_error`` for :func:`direct`: print the traceback once, remember it, set ``stop``."""
    import sys
    import traceback

    def on_error(exc: BaseException) -> None:
        failures.append(exc)
        stop.set()  # first: printing may fail too (a full disk holds the log)
        if len(failures) == 1:
            try:
                print(f"{who}: error in a Zenoh callback:", file=sys.stderr)
                traceback.print_exception(exc, file=sys.stderr)
                sys.stderr.flush()
            except OSError:
                pass

    return on_error


class UndeclaredPublisher:
    """``session.put`` on one key, with the part of a declared publisher's interface we use.

    Zenoh's declared publishers filter on the writer side: a client sends nothing until its
    router has declared it a matching subscriber. Over a link that loses messages (UDP, which
    Zenoh does not retransmit on) that declaration can be lost, and the publisher then stays
    silent for good — measured: a robot on UDP with 30 % input loss had none of its 801
    commands reach the plant in 3 runs of 10, the plant's subscriber having been declared after
    the loss began (tests/test_netns.py). An undeclared put always goes to the router."""

    __slots__ = ("_key", "_put")

    def __init__(self, session: zenoh.Session, key: str):
        self._key, self._put = zenoh.KeyExpr(key), session.put

    def put(self, payload) -> None:
        self._put(self._key, payload)

    def undeclare(self) -> None:
        pass


@functools.lru_cache(maxsize=8)
def unreliable_links(opts: ZenohOptions) -> bool:
    """Whether the session of ``opts`` may run over a link that loses messages (a ``udp/``
    endpoint to connect to or to listen on, from the options or the config file)."""
    conf = build_config(opts)
    endpoints: list = []
    for key in ("connect/endpoints", "listen/endpoints"):
        try:
            v = json.loads(conf.get_json(key))
        except Exception:  # an absent key
            continue
        if isinstance(v, dict):  # per-mode lists
            endpoints += [e for lst in v.values() for e in (lst or [])]
        elif isinstance(v, list):
            endpoints += v
    return any(str(e).startswith("udp/") for e in endpoints)


def declare_publisher(session: zenoh.Session, key: str, opts: ZenohOptions):
    """A declared publisher, or an :class:`UndeclaredPublisher` when the links may lose
    messages (see there): on TCP, TLS or QUIC declarations cannot be lost."""
    if unreliable_links(opts):
        return UndeclaredPublisher(session, key)
    return session.declare_publisher(key)


def open_session(opts: ZenohOptions) -> zenoh.Session:
    # Zenoh's own log (to stderr) when RUST_LOG asks for it, e.g. RUST_LOG=zenoh_transport=debug;
    # without the variable nothing is installed and Zenoh stays silent
    zenoh.try_init_log_from_env()
    return zenoh.open(build_config(opts))
