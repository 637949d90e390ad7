"""Test hosts as Linux network namespaces joined by veth pairs (the multi-host tests).

Every namespace, veth pair and address is made here and removed when the ``Hosts`` context exits (also after a
failure): nothing is routed beyond the pairs, so no packet can leave them. Needs root and ``ip`` (iproute2);
``unavailable()`` says why not, for a skip.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], check=check, capture_output=True, text=True, timeout=30)


def unavailable() -> str | None:
    """Why network namespaces cannot be made here (None if they can)."""
    if shutil.which("ip") is None:
        return "no 'ip' command (Debian package iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    probe = f"fcsprobe{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"'ip netns add' refused: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Link:
    """A veth pair between two hosts: ``a`` and ``b`` are host names, ``addr_a``/``addr_b`` their addresses."""

    a: str
    b: str
    addr_a: str
    addr_b: str
    dev_a: str
    dev_b: str


@dataclass
class Hosts:
    """Namespaces ``<tag><name>`` for every name, and veth links between pairs of them (point-to-point /30s in
    10.213.<k>.0, k = the link's index: addresses that exist only inside these namespaces)."""

    names: Sequence[str]
    links: Sequence[tuple[str, str]]
    tag: str = field(default_factory=lambda: f"fcs{os.getpid() % 100000}")
    made: list[str] = field(default_factory=list)
    link_of: dict[tuple[str, str], Link] = field(default_factory=dict)

    def ns(self, host: str) -> str:
        return f"{self.tag}{host}"

    def __enter__(self) -> Hosts:
        try:
            for h in self.names:
                _ip("netns", "add", self.ns(h))
                self.made.append(self.ns(h))
                _ip("-n", self.ns(h), "link", "set", "lo", "up")
            for k, (a, b) in enumerate(self.links):
                dev_a, dev_b = f"{self.tag}{a}{b}"[:15], f"{self.tag}{b}{a}"[:15]
                _ip("link", "add", dev_a, "netns", self.ns(a), "type", "veth", "peer", "name", dev_b, "netns",
                    self.ns(b))  # fmt: skip
                link = Link(a, b, f"10.213.{k}.1", f"10.213.{k}.2", dev_a, dev_b)
                _ip("-n", self.ns(a), "addr", "add", f"{link.addr_a}/30", "dev", dev_a)
                _ip("-n", self.ns(b), "addr", "add", f"{link.addr_b}/30", "dev", dev_b)
                _ip("-n", self.ns(a), "link", "set", dev_a, "up")
                _ip("-n", self.ns(b), "link", "set", dev_b, "up")
                self.link_of[(a, b)] = self.link_of[(b, a)] = link
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        for ns in reversed(self.made):  # deleting a namespace deletes its veth ends (and so their peers)
            _ip("netns", "del", ns, check=False)
        self.made.clear()

    def address(self, host: str, towards: str) -> str:
        """``host``'s address on its link to ``towards``."""
        link = self.link_of[(host, towards)]
        return link.addr_a if link.a == host else link.addr_b

    def set_link(self, a: str, b: str, up: bool) -> None:
        """Cut (``up=False``) or restore the link between ``a`` and ``b`` (both ends)."""
        link = self.link_of[(a, b)]
        state = "up" if up else "down"
        _ip("-n", self.ns(link.a), "link", "set", link.dev_a, state)
        _ip("-n", self.ns(link.b), "link", "set", link.dev_b, state)

    def popen(self, host: str, argv: Sequence[str], log: Path, env: dict[str, str] | None = None,
              cwd: Path | None = None) -> subprocess.Popen[bytes]:  # fmt: skip
        """Start ``argv`` inside ``host``'s namespace (``ip netns exec`` execs it: the pid is the program's), its
        stdout and stderr into ``log``."""
        fh: IO[bytes] = open(log, "wb")  # noqa: SIM115 - the child holds it; closed with the process
        try:
            return subprocess.Popen(["ip", "netns", "exec", self.ns(host), *argv], stdout=fh,
                                    stderr=subprocess.STDOUT, env=env, cwd=cwd)  # fmt: skip
        finally:
            fh.close()
