"""Real network faults for tests: a process in its own network namespace behind a veth link.

It needs no netem (which a kernel may lack): namespaces and veth pairs work as root, and
so does ``iptables -m statistic`` where the iptables package is installed. ``Link`` creates a
namespace with one veth pair to the host (``host_ip`` on the host side, ``ns_ip`` inside),
runs commands inside it, cuts and heals the link, and optionally drops a random fraction
of packets. Over TCP (Zenoh's links) loss becomes retransmission stalls, not lost
messages; a cut longer than the Zenoh lease closes the session, and clients reconnect when
it heals. A process inside should run in ``client`` mode (a peer would advertise its
namespace-local addresses to the mesh).

Everything is removed by ``remove()`` (also on exit of the ``with`` block); the namespace
is deleted with its veth pair. Use ``unavailable()`` to skip where this cannot run.
Processes started inside should be ended before ``remove()``: a namespace lives on while a
process is in it (its host-side link is deleted regardless).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path


def unavailable_quick() -> str:
    """``unavailable`` without the probe: root and the ip command."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    return "" if shutil.which("ip") else "the ip command (iproute2) is not installed"


def unavailable() -> str:
    """Why network namespaces cannot be used here ("" when they can). Being root is not
    enough in a container without CAP_NET_ADMIN: this creates (and deletes) a namespace and
    a veth pair to find out."""
    return unavailable_quick() or _probe(())


def loss_unavailable() -> str:
    """Why random packet loss cannot be injected here ("" when it can): also tries an
    ``iptables -m statistic`` rule in a scratch namespace (the kernel may lack the module)."""
    if os.geteuid() == 0 and shutil.which("ip") and not shutil.which("iptables"):
        return "iptables is not installed (Debian package iptables)"
    return unavailable() or _probe(("iptables", "-A", "OUTPUT", "-m", "statistic", "--mode",
                                    "random", "--probability", "0.5", "-j", "DROP"))


def _probe(inside: Sequence[str]) -> str:
    name = f"gcbhaprobe{os.getpid()}"
    host, peer = f"gp{os.getpid()}a", f"gp{os.getpid()}b"
    try:
        _run("ip", "netns", "add", name)
        _run("ip", "link", "add", host, "type", "veth", "peer", "name", peer)
        _run("ip", "link", "set", peer, "netns", name)
        if inside:
            _run("ip", "netns", "exec", name, *inside)
        return ""
    except (OSError, subprocess.SubprocessError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
        return f"cannot {'add an iptables rule in' if inside else 'create'} a network " \
               f"namespace here: {first}"
    finally:
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
        subprocess.run(["ip", "link", "del", host], capture_output=True, timeout=30)


def _run(*argv: str) -> str:
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=30)
    if proc.returncode:
        raise OSError(f"{' '.join(argv)}: {proc.stderr.strip() or proc.returncode}")
    return proc.stdout


def free_index(net: int = 213, start: int = 0) -> int:
    """An ``index`` whose subnet ``10.<net>.<index>.0/30`` no interface of the host uses, so
    that links of concurrent test runs do not shadow each other's routes (the first one
    from ``start`` on, cyclically; there is a small race between two callers)."""
    used = set()
    for line in _run("ip", "-o", "-4", "addr", "show").splitlines():
        for word in line.split():
            parts = word.split("/")[0].split(".")
            if len(parts) == 4 and parts[0] == "10" and parts[1] == str(net):
                used.add(int(parts[2]))
    for k in range(256):
        index = (start + k) % 256
        if index not in used:
            return index
    raise OSError(f"no free subnet left in 10.{net}.0.0/16")


def remove_stale() -> list[str]:
    """Delete the namespaces (and their host-side links) that ``Link`` or the probe made in
    processes that no longer exist, e.g. a test run that was SIGKILLed; return their names.
    Namespaces of live processes are left alone."""
    if unavailable_quick():
        return []
    gone = []
    for line in _run("ip", "netns", "list").splitlines():
        name = line.split()[0] if line.split() else ""
        m = re.fullmatch(r"gcbha(?:probe)?(\d+)(?:x(\d+))?", name)
        if m is None or Path(f"/proc/{m.group(1)}").exists():
            continue
        subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)
        host = f"gh{m.group(1)}x{m.group(2)}" if m.group(2) else f"gp{m.group(1)}a"
        subprocess.run(["ip", "link", "del", host], capture_output=True, timeout=30)
        gone.append(name)
    return gone


@dataclass
class Link:
    """A network namespace joined to the host by one veth pair (a /30 subnet).

    ``index`` (0-255) picks the subnet ``10.<net>.<index>.0/30`` and the interface names,
    so that several links can coexist (``free_index`` finds an unused one); names include
    the creating process id (``remove_stale`` deletes those whose process has gone).
    """

    index: int = 0
    net: int = 213
    name: str = field(init=False)
    host_if: str = field(init=False)
    ns_if: str = field(init=False)
    host_ip: str = field(init=False)
    ns_ip: str = field(init=False)
    created: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if not 0 <= self.index <= 255:
            raise ValueError(f"index: expected 0..255, got {self.index}")
        tag = f"{os.getpid()}x{self.index}"
        self.name = f"gcbha{tag}"
        self.host_if, self.ns_if = f"gh{tag}", f"gn{tag}"  # at most 15 characters
        self.host_ip, self.ns_ip = f"10.{self.net}.{self.index}.1", f"10.{self.net}.{self.index}.2"

    def create(self) -> Link:
        why = unavailable()
        if why:
            raise OSError(why)
        self.created = True
        try:
            _run("ip", "netns", "add", self.name)
            _run("ip", "link", "add", self.host_if, "type", "veth", "peer", "name", self.ns_if)
            _run("ip", "link", "set", self.ns_if, "netns", self.name)
            _run("ip", "addr", "add", f"{self.host_ip}/30", "dev", self.host_if)
            _run("ip", "link", "set", self.host_if, "up")
            self.exec_ok("ip", "addr", "add", f"{self.ns_ip}/30", "dev", self.ns_if)
            self.exec_ok("ip", "link", "set", self.ns_if, "up")
            self.exec_ok("ip", "link", "set", "lo", "up")
        except BaseException:
            self.remove()
            raise
        return self

    def command(self, argv: Sequence[str]) -> list[str]:
        """``argv`` wrapped to run inside the namespace (for ``subprocess.Popen``)."""
        return ["ip", "netns", "exec", self.name, *argv]

    def exec_ok(self, *argv: str) -> None:
        _run(*self.command(argv))

    def cut(self) -> None:
        """Partition: take the host side of the link down (no package needed)."""
        _run("ip", "link", "set", self.host_if, "down")

    def heal(self) -> None:
        """Bring the link back up and flush any loss rules."""
        _run("ip", "link", "set", self.host_if, "up")
        if shutil.which("iptables"):
            self.exec_ok("iptables", "-F")

    def set_loss(self, probability: float) -> None:
        """Drop this fraction of packets entering and leaving the namespace (iptables)."""
        why = loss_unavailable()
        if why:
            raise OSError(why)
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"probability: expected 0..1, got {probability}")
        self.exec_ok("iptables", "-F")
        for chain in ("INPUT", "OUTPUT"):
            self.exec_ok("iptables", "-A", chain, "-m", "statistic", "--mode", "random",
                         "--probability", f"{probability:.4f}", "-j", "DROP")

    def dropped_packets(self) -> int:
        """Packets the loss rules have dropped so far (0 without rules)."""
        if not shutil.which("iptables"):
            return 0
        total = 0
        for chain in ("INPUT", "OUTPUT"):
            out = _run(*self.command(["iptables", "-L", chain, "-v", "-x", "-n"]))
            for line in out.splitlines()[2:]:
                words = line.split()
                if len(words) > 2 and words[2] == "DROP":
                    total += int(words[0])
        return total

    def remove(self) -> None:
        """Delete the namespace (and with it the veth pair). Idempotent."""
        if not self.created:
            return
        self.created = False
        subprocess.run(["ip", "netns", "del", self.name], capture_output=True, timeout=30)
        subprocess.run(["ip", "link", "del", self.host_if], capture_output=True, timeout=30)

    def __enter__(self) -> Link:
        return self.create()

    def __exit__(self, *_: object) -> None:
        self.remove()
