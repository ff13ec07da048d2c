"""``swarmrt router``: a Zenoh session in router mode, for hosts (or runs) that need one."""

from __future__ import annotations

import argparse
import threading

from swarmrt.runtime.proc import (
    add_zenoh_args,
    exit_now,
    install_stop_handlers,
    watch_parent,
    zenoh_options,
)
from swarmrt.runtime.zconfig import open_session


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt router", description="Run a Zenoh router.")
    add_zenoh_args(p, default_mode="router")
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    session = open_session(zenoh_options(ns))
    try:
        print("router ready", flush=True)
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    exit_now(main())
