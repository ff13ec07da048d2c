"""A userspace TCP relay that delays every byte by a fixed time (the approach of toxiproxy).

    python -m tests.netrelay LISTEN_HOST:PORT UPSTREAM_HOST:PORT --delay-ms 100

Each accepted connection is paired with a new connection to the upstream; in both directions
every chunk read is written ``delay_ms`` later, in order (a link with a fixed one-way delay and
unlimited bandwidth). Prints ``relay ready`` once listening; stops on SIGTERM/SIGINT. Used by
tests/test_netns.py between network namespaces, where ``tc netem`` is not available.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import time


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, delay_s: float) -> None:
    q: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()

    async def read() -> None:
        try:
            while data := await reader.read(65536):
                q.put_nowait((time.monotonic() + delay_s, data))
        except (ConnectionError, OSError):
            # a reset (a socket closed with unread input sends RST): what was read before it
            # is still delivered, as a delay line would. Dropping it lost a robot's final
            # counters (sent just before it closed) and failed test_relay in CI with "drop 0.16"
            pass
        q.put_nowait((time.monotonic() + delay_s, b""))

    async def write() -> None:
        try:
            while True:
                due, data = await q.get()
                wait = due - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                if not data:
                    break
                writer.write(data)
                await writer.drain()
        except (ConnectionError, OSError):
            pass  # the far side is gone: nothing more can be delivered

    try:
        await asyncio.gather(read(), write())
    finally:
        writer.close()


async def _serve(listen: tuple[str, int], upstream: tuple[str, int], delay_s: float) -> None:
    async def handle(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        try:
            ur, uw = await asyncio.open_connection(*upstream)
        except OSError:
            w.close()
            return
        await asyncio.gather(_pump(r, uw, delay_s), _pump(ur, w, delay_s))

    server = await asyncio.start_server(handle, *listen)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    print("relay ready", flush=True)
    async with server:
        await stop.wait()


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host, int(port)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.netrelay", description=__doc__)
    p.add_argument("listen", type=_addr)
    p.add_argument("upstream", type=_addr)
    p.add_argument("--delay-ms", type=float, required=True, help="one-way delay, each direction")
    ns = p.parse_args(argv)
    asyncio.run(_serve(ns.listen, ns.upstream, ns.delay_ms / 1e3))
    return 0


if __name__ == "__main__":
    sys.exit(main())
