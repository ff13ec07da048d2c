"""What every swarmrt child process shares: parent-death handling, clean stop, common flags.

Pitfalls handled here (measured with eclipse-zenoh 1.10.2):

* a process holding a callback subscriber hangs at interpreter exit unless ``session.close()``
  runs first — :class:`SessionScope` closes it in ``finally``;
* Python's default SIGTERM skips cleanup — :func:`install_stop_handlers` turns SIGTERM/SIGINT
  into a :class:`threading.Event`;
* a child must not outlive ``swarmrt up``, even when ``up`` is SIGKILLed — :func:`watch_parent`
  sets ``PR_SET_PDEATHSIG`` (Linux) and a watchdog thread that polls the parent pid, and ends
  (``os._exit``) a child still alive :data:`ORPHAN_EXIT_S` after its parent's death.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from pathlib import Path

from swarmrt.runtime.zconfig import (
    DEFAULT_CONNECT_TIMEOUT_S,
    TlsFiles,
    ZenohOptions,
    default_lease_ms,
)

PARENT_ENV = "SWARMRT_PARENT_PID"
ORPHAN_EXIT_S = 5.0  # a child still alive this long after its parent's death is ended
EXIT_ORPHANED = 4
PR_SET_PDEATHSIG = 1


def exit_now(code: int) -> None:
    """End a role process once its work is done and its files are closed: flush the standard
    streams and ``os._exit``. The interpreter's own teardown (a full garbage collection of a
    long run's objects, Zenoh's runtime) took ~1 s per process here, and a run that ends — a
    stall, a stop — waited for it in every child."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def install_stop_handlers(stop: threading.Event) -> None:
    """SIGTERM and SIGINT set ``stop`` instead of killing the interpreter mid-cleanup.

    The handler takes no lock: it writes a byte to a pipe and a relay thread sets ``stop``.
    Calling ``stop.set()`` in the handler itself deadlocks when a second signal arrives while
    the first handler (or the main thread) holds the Event's lock — which happens when
    ``swarmrt up`` is SIGKILLed: the parent-death signal and the watchdog's SIGTERM come
    microseconds apart, and robots were left running forever (tests/test_crash.py).
    """
    r, w = os.pipe()
    os.set_blocking(w, False)

    def relay() -> None:
        os.read(r, 1)
        stop.set()

    threading.Thread(target=relay, name="stop-relay", daemon=True).start()

    def handler(signum, frame):
        with contextlib.suppress(OSError):  # the pipe is full: a stop is already on its way
            os.write(w, b"s")

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def watch_parent(stop: threading.Event) -> None:
    """Stop this process when the parent named in ``$SWARMRT_PARENT_PID`` goes away."""
    raw = os.environ.get(PARENT_ENV)
    if not raw:
        return
    parent = int(raw)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect: nothing to save yet
        os._exit(EXIT_ORPHANED)

    def poll() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        stop.set()
        os.kill(os.getpid(), signal.SIGTERM)
        # a clean stop takes well under a second; a process still here is stuck in a call that
        # cannot be interrupted (zenoh.open retrying, for --connect-timeout seconds, a router
        # that died with the parent): end it rather than leave an orphan
        time.sleep(ORPHAN_EXIT_S)
        os._exit(EXIT_ORPHANED)

    threading.Thread(target=poll, name="parent-watch", daemon=True).start()


def add_zenoh_args(p: argparse.ArgumentParser, default_mode: str = "client") -> None:
    """The Zenoh flags of every role (see :mod:`swarmrt.runtime.zconfig` for what they set)."""
    p.add_argument("--zmode", choices=["client", "peer", "router"], default=default_mode,
                   help=f"Zenoh mode of this process (default {default_mode})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to (repeatable), e.g. tcp/10.0.0.1:7447")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-config", type=Path, default=None, metavar="PATH",
                   help="Zenoh JSON5 config file used as the base")
    p.add_argument("--connect-timeout", type=float, default=DEFAULT_CONNECT_TIMEOUT_S,
                   metavar="S", help="seconds a client retries its endpoints before failing "
                   f"(0: at once; default {DEFAULT_CONNECT_TIMEOUT_S:g})")
    p.add_argument("--lease-ms", type=int, default=None, metavar="MS",
                   help="transport lease: a peer that hears nothing from this process for this "
                        "long drops its session (default: 600000 in lockstep and for a router, "
                        "1000 in real time; raise it on lossy links)")
    g = p.add_argument_group("closed swarm (mutual TLS, user/password, access control)")
    g.add_argument("--secure", type=Path, default=None, metavar="DIR",
                   help="certificates from `swarmrt certs DIR`: this process's by its role")
    g.add_argument("--tls-ca", type=Path, default=None, metavar="PATH",
                   help="CA certificate (PEM), instead of --secure")
    g.add_argument("--tls-cert", type=Path, default=None, metavar="PATH",
                   help="this process's certificate (PEM), instead of --secure")
    g.add_argument("--tls-key", type=Path, default=None, metavar="PATH",
                   help="this process's private key (PEM), instead of --secure")
    g.add_argument("--user", default=None, metavar="NAME",
                   help="Zenoh user/password authentication: the user name")
    g.add_argument("--password-file", type=Path, default=None, metavar="PATH",
                   help="file holding the password of --user")
    g.add_argument("--auth-dictionary", type=Path, default=None, metavar="PATH",
                   help="router: file of user:password lines")
    g.add_argument("--access-control", type=Path, default=None, metavar="PATH",
                   help="router: JSON5 access_control section (default with --secure: "
                        "DIR/access_control.json5)")
    # whose certificate --secure picks: "swarmrt agent" → the robot id, else the role's name
    p.set_defaults(zrole=p.prog.rsplit(" ", 1)[-1])


def zenoh_options(ns: argparse.Namespace) -> ZenohOptions:
    tls = None
    given = [ns.tls_ca, ns.tls_cert, ns.tls_key]
    if any(given):
        if not all(given):
            raise SystemExit("error: --tls-ca, --tls-cert and --tls-key go together")
        tls = TlsFiles(ns.tls_ca, ns.tls_cert, ns.tls_key)
    identity = getattr(ns, "robot", None) if ns.zrole == "agent" else ns.zrole
    return ZenohOptions(
        mode=ns.zmode,
        connect=tuple(ns.connect),
        listen=tuple(ns.listen),
        config_file=ns.zenoh_config,
        connect_timeout_s=ns.connect_timeout,
        lease_ms=(ns.lease_ms if ns.lease_ms is not None
                  else default_lease_ms(getattr(ns, "clock", None))),
        tls=tls,
        secure_dir=ns.secure,
        identity=identity,
        user=ns.user,
        password_file=ns.password_file,
        auth_dictionary=ns.auth_dictionary,
        access_control=ns.access_control,
    )


class _ImportAction(argparse.Action):
    """``--import MODULE``: an override appending to ``[agents] modules`` (kept in order with
    the ``--set`` overrides)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from swarmrt.topology import import_override

        namespace.overrides = [*(namespace.overrides or []), import_override(str(values))]


def add_common_args(p: argparse.ArgumentParser) -> None:
    """The arguments every role but the router takes: the scenario, the run, overrides."""
    p.add_argument("topology", type=Path, metavar="TOPOLOGY",
                   help="scenario file (TOML); the same on every host")
    p.add_argument("--run-id", required=True, metavar="ID",
                   help="run id (namespaces every key); the same for every process of the run")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a topology key (repeatable); the same on every host")
    p.add_argument("--import", dest="overrides", action=_ImportAction, metavar="MODULE",
                   help="import a module (or .py file) that registers agents (repeatable)")
    p.add_argument("--fault", dest="faults", action="append", default=[], metavar="SPEC",
                   help="a fault, 'KIND key=value …' (repeatable); the same on every host")
    add_zenoh_args(p)
