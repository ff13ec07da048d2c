"""Linux network namespaces as hosts, for tests that run a swarm across a real (virtual) network.

A :class:`NetLab` makes one namespace per host and one more holding a bridge; each host has an
``eth0`` (a veth whose peer is a port of the bridge) with a 10.77.0.x/24 address, and ``lo``.
Addresses exist only inside these namespaces: all traffic stays between the lab's hosts.
:meth:`NetLab.close` deletes every namespace (and so every veth); it is safe to call twice.

Needs root, iproute2 (``ip netns``) and, for impairments, nftables (``nft``);
:func:`missing_capability` says which one is absent.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Mapping, Sequence

SUBNET = "10.77.0"


def _run(argv: Sequence[str], stdin: str | None = None) -> subprocess.CompletedProcess:
    r = subprocess.run(list(argv), input=stdin, capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {r.stderr.strip() or r.stdout.strip()}")
    return r


def missing_capability(need_nft: bool = False) -> str | None:
    """Why a network-namespace test cannot run here, or None."""
    if os.geteuid() != 0:
        return f"needs root to create network namespaces (euid {os.geteuid()})"
    if shutil.which("ip") is None:
        return "needs iproute2 (`ip`): apt-get install iproute2"
    if need_nft and shutil.which("nft") is None:
        return "needs nftables (`nft`): apt-get install nftables"
    probe = f"srtprobe{os.getpid()}"
    try:
        _run(["ip", "netns", "add", probe])
    except (RuntimeError, OSError) as exc:
        return f"`ip netns add` fails: {exc}"
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


class NetLab:
    """Hosts ``name -> last octet`` on one bridge (10.77.0.0/24)."""

    def __init__(self, hosts: Mapping[str, int], prefix: str | None = None):
        self.prefix = prefix or f"srt{os.getpid() % 100000}"
        self.hosts = dict(hosts)
        self.bridge = f"{self.prefix}-br"
        self.made: list[str] = []

    def ns(self, host: str) -> str:
        return f"{self.prefix}-{host}"

    def ip(self, host: str) -> str:
        return f"{SUBNET}.{self.hosts[host]}"

    def open(self) -> NetLab:
        try:
            self._make(self.bridge)
            br = ["ip", "-n", self.bridge]
            _run([*br, "link", "add", "br0", "type", "bridge"])
            _run([*br, "link", "set", "br0", "up"])
            for i, host in enumerate(self.hosts):
                ns = self._make(self.ns(host))
                port = f"p{i}"
                _run(["ip", "link", "add", "eth0", "netns", ns, "type", "veth",
                      "peer", "name", port, "netns", self.bridge])
                _run([*br, "link", "set", port, "master", "br0", "up"])
                _run(["ip", "-n", ns, "addr", "add", f"{self.ip(host)}/24", "dev", "eth0"])
                _run(["ip", "-n", ns, "link", "set", "eth0", "up"])
        except BaseException:
            self.close()
            raise
        return self

    def _make(self, ns: str) -> str:
        _run(["ip", "netns", "add", ns])
        self.made.append(ns)
        _run(["ip", "-n", ns, "link", "set", "lo", "up"])
        return ns

    def exec_argv(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``host``'s namespace (``ip netns exec`` execs it: same pid)."""
        return ["ip", "netns", "exec", self.ns(host), *argv]

    def nft(self, host: str, rules: str) -> None:
        """Load an nftables ruleset inside ``host``'s namespace."""
        _run(self.exec_argv(host, ["nft", "-f", "-"]), stdin=rules)

    def nft_flush(self, host: str) -> None:
        _run(self.exec_argv(host, ["nft", "flush", "ruleset"]))

    def drop_input(self, host: str, percent: int) -> None:
        """Drop ``percent`` % of the packets ``host`` receives on eth0, at random (nftables)."""
        self.nft(host, f"""table inet swarmrt_loss {{
  chain input {{
    type filter hook input priority 0; policy accept;
    iifname "eth0" numgen random mod 100 < {int(percent)} counter drop
  }}
}}
""")

    def dropped_counter(self, host: str) -> tuple[int, int]:
        """(packets, bytes) the :meth:`drop_input` rule dropped so far."""
        out = _run(self.exec_argv(host, ["nft", "list", "table", "inet", "swarmrt_loss"])).stdout
        for line in out.splitlines():
            if "counter packets" in line:
                words = line.split()
                i = words.index("packets")
                return int(words[i + 1]), int(words[words.index("bytes") + 1])
        return 0, 0

    def close(self) -> None:
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.made.clear()

    def __enter__(self) -> NetLab:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()
