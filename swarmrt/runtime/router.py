"""``swarmrt router``: a Zenoh session in router mode, for hosts (or runs) that need one.

``--until-run-end RUN_ID``: the router ends by itself once run RUN_ID is over — its supervisor
came and went and no process of the run still holds a liveliness token (so a robot that missed
the stop order keeps the router until it is stopped, and its final counters still get out). A
compose project uses it so that the router's container ends with the run (docker/compose.yaml).
"""

from __future__ import annotations

import argparse
import threading

from swarmrt import keys
from swarmrt.runtime.proc import (
    add_zenoh_args,
    exit_now,
    install_stop_handlers,
    watch_parent,
    zenoh_options,
)
from swarmrt.runtime.zconfig import open_session


class RunWatch:
    """Liveliness of one run's processes: ``over`` is set once the supervisor has been seen and
    no process of the run is left; ``then`` (e.g. the router's stop) with it."""

    def __init__(self, then: threading.Event | None = None):
        self.over = threading.Event()
        self.then = then
        self.alive: set[str] = set()
        self.seen_supervisor = False
        self._lock = threading.Lock()

    def change(self, proc: str, present: bool) -> None:
        with self._lock:
            if present:
                self.alive.add(proc)
                self.seen_supervisor |= proc == "supervisor"
            else:
                self.alive.discard(proc)
            if self.seen_supervisor and not self.alive:
                self.over.set()
                if self.then is not None:
                    self.then.set()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt router", description="Run a Zenoh router.")
    add_zenoh_args(p, default_mode="router")
    p.add_argument("--until-run-end", metavar="RUN_ID", default=None,
                   help="end once run RUN_ID is over: its supervisor came and went and no "
                        "process of the run is left (a container that ends with the run)")
    ns = p.parse_args(argv)
    if ns.until_run_end is not None:
        try:
            keys.check_run_id(ns.until_run_end)
        except ValueError as exc:
            p.error(f"--until-run-end: {exc}")
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    watch = RunWatch(stop)
    session = open_session(zenoh_options(ns))
    try:
        if ns.until_run_end is not None:
            import zenoh

            delete = zenoh.SampleKind.DELETE
            sub = session.liveliness().declare_subscriber(  # noqa: F841 (held while it serves)
                keys.all_alive(ns.until_run_end),
                lambda s: watch.change(keys.last_chunk(str(s.key_expr)), s.kind != delete),
                history=True)
        print("router ready", flush=True)
        stop.wait()
    finally:
        session.close()
    if watch.over.is_set():
        print(f"router: run {ns.until_run_end} is over", flush=True)
    return 0


if __name__ == "__main__":
    exit_now(main())
