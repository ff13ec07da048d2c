"""Record a run's stats messages and liveliness changes as JSON lines (a test's eyes on the bus).

    python -m tests.zenohtap --run-id RUN --connect ENDPOINT --out FILE

Each line: ``{"t": wall time [s], "kind": "stats", "id": proc, "counters": {…}}`` or
``{"t": …, "kind": "alive" | "gone", "id": proc}``. Runs until SIGTERM/SIGINT. Used where the
test process cannot open a session itself (it is outside the network namespaces).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

from swarmrt import keys, messages
from swarmrt.runtime.proc import install_stop_handlers
from swarmrt.runtime.zconfig import ZenohOptions, open_session


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.zenohtap")
    p.add_argument("--run-id", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--out", type=Path, required=True)
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    import zenoh

    lock = threading.Lock()
    fh = ns.out.open("a", buffering=1)

    def write(rec: dict) -> None:
        with lock:
            fh.write(json.dumps(dict(rec, t=time.time())) + "\n")

    def on_stats(sample) -> None:
        try:
            m = messages.decode(sample.payload.to_bytes(), "stats")
        except messages.BadMessage:
            return
        write({"kind": "stats", "id": m["id"], "counters": m["counters"]})

    def on_alive(sample) -> None:
        gone = sample.kind == zenoh.SampleKind.DELETE
        write({"kind": "gone" if gone else "alive", "id": keys.last_chunk(str(sample.key_expr))})

    session = open_session(ZenohOptions(connect=(ns.connect,)))
    try:
        subs = [session.declare_subscriber(keys.all_stats(ns.run_id), on_stats),
                session.liveliness().declare_subscriber(keys.all_alive(ns.run_id), on_alive,
                                                        history=True)]
        print("tap ready", flush=True)
        stop.wait()
        for s in subs:
            s.undeclare()
    finally:
        session.close()
        fh.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
