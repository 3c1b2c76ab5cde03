"""Field links on one machine: every host in its own network namespace, bridged, with delay, loss and cuts.

``Netns`` creates one namespace per host (a vehicle id, or ``"gcs"``) and a hub
namespace holding a bridge; each host gets a veth ``eth0`` into the bridge and
the address ``10.77.<k>.<10 + id>`` (the GCS ``.2``), and its own loopback (the
vehicle's sitl and agentd talk MAVLink on it). ``k`` is the first subnet whose
hub name is free, claimed atomically by ``ip netns add``, so parallel runs never
share a name or a subnet. Nothing is created in the root namespace: the bridge,
every address and every iptables rule live in namespaces this object made, and
``close()`` (or leaving the ``with``) deletes them, even after a failure.

Per directed link ``a -> b``: a one-way delay (``a``'s OUTPUT to ``b`` goes to
an NFQUEUE delayer, :mod:`sitl.fleet.delayer`, inside ``a``), a loss probability
(``b``'s INPUT from ``a`` dropped with ``-m statistic --mode random``), and a
cut (``b``'s INPUT from ``a`` dropped). Each change rewrites the affected
namespaces' filter tables with one ``iptables-restore``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sitl.fleet.launcher import die_with_parent

Host = int | str  # a vehicle id, or "gcs"
GCS = "gcs"
SUBNETS = range(1, 251)
MAX_HOSTS = 200


class NetnsError(RuntimeError):
    """A namespace, link or rule could not be set up (the message names the command)."""


def available() -> str | None:
    """Why namespace tests cannot run here (None when they can: root, ip, iptables, NetfilterQueue)."""
    if os.geteuid() != 0:
        return "needs root (network namespaces, iptables)"
    for tool in ("ip", "iptables-restore"):
        if shutil.which(tool) is None:
            return f"needs {tool} (make setup installs it)"
    try:
        import netfilterqueue  # noqa: F401
    except ImportError:
        return "needs the NetfilterQueue package (make setup installs it)"
    return None


def _run(argv: Sequence[str], stdin: str | None = None) -> str:
    r = subprocess.run(list(argv), input=stdin, capture_output=True, text=True, timeout=30)
    if r.returncode != 0:
        raise NetnsError(f"{' '.join(argv)}: {r.stderr.strip() or r.stdout.strip() or f'exit {r.returncode}'}")
    return r.stdout


@dataclass
class Link:
    """What one directed link does to packets."""

    delay_ms: float = 0.0
    loss: float = 0.0
    cut: bool = False


@dataclass
class Netns:
    """Namespaces for ``hosts`` joined by a bridge; a context manager that removes all it made."""

    hosts: Sequence[Host]
    subnet: int = 0  # 0: the first free one
    links: dict[tuple[Host, Host], Link] = field(default_factory=dict)
    _made: list[str] = field(default_factory=list)
    _delayers: dict[Host, subprocess.Popen[str]] = field(default_factory=dict)
    _tmp: Path | None = None

    def __post_init__(self) -> None:
        ids = [h for h in self.hosts if h != GCS]
        if len(set(self.hosts)) != len(self.hosts):
            raise ValueError(f"hosts must be distinct, got {list(self.hosts)}")
        if any(not isinstance(h, int) or isinstance(h, bool) or not 1 <= h <= MAX_HOSTS for h in ids):
            raise ValueError(f"vehicle hosts must be ids 1..{MAX_HOSTS}, got {ids}")

    # ------------------------------------------------------------ naming

    @property
    def prefix(self) -> str:
        return f"fl{self.subnet}"

    def ns(self, host: Host) -> str:
        """The namespace name of ``host``."""
        return f"{self.prefix}-{'gcs' if host == GCS else f'v{host}'}"

    def addr(self, host: Host) -> str:
        """The address of ``host`` on the bridge."""
        return f"10.77.{self.subnet}.{2 if host == GCS else 10 + int(host)}"

    def exec_argv(self, host: Host, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``host``'s namespace (``ip netns exec`` keeps the environment)."""
        return ["ip", "netns", "exec", self.ns(host), *argv]

    # ------------------------------------------------------------ lifecycle

    def __enter__(self) -> "Netns":
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Claim a subnet, create the hub with its bridge, and one namespace per host linked to it."""
        hub = self._claim_subnet()
        _run(["ip", "-n", hub, "link", "add", "br0", "type", "bridge"])
        _run(["ip", "-n", hub, "link", "set", "br0", "up"])
        self._tmp = Path(tempfile.mkdtemp(prefix=f"{self.prefix}-"))
        for host in self.hosts:
            name = self.ns(host)
            _run(["ip", "netns", "add", name])
            self._made.append(name)
            port = f"p{'gcs' if host == GCS else host}"
            _run(["ip", "-n", hub, "link", "add", port, "type", "veth", "peer", "name", "eth0", "netns", name])
            _run(["ip", "-n", hub, "link", "set", port, "master", "br0", "up"])
            _run(["ip", "-n", name, "addr", "add", f"{self.addr(host)}/24", "dev", "eth0"])
            _run(["ip", "-n", name, "link", "set", "eth0", "up"])
            _run(["ip", "-n", name, "link", "set", "lo", "up"])

    def _claim_subnet(self) -> str:
        existing = set(_run(["ip", "netns", "list"]).split())
        for k in ([self.subnet] if self.subnet else SUBNETS):
            self.subnet = k
            hub = f"{self.prefix}-hub"
            if hub in existing:
                continue
            if subprocess.run(["ip", "netns", "add", hub], capture_output=True).returncode == 0:
                self._made.append(hub)
                return hub
        raise NetnsError("no free 10.77.<k>.0/24 subnet (stale fl<k>-hub namespaces? `ip netns list`)")

    def close(self) -> None:
        """Stop the delayers and delete every namespace this object made (their rules go with them)."""
        for proc in self._delayers.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(2)
        self._delayers.clear()
        for name in reversed(self._made):
            subprocess.run(["ip", "netns", "del", name], capture_output=True)
        self._made.clear()
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None

    # ------------------------------------------------------------ link conditions

    def link(self, a: Host, b: Host) -> Link:
        return self.links.setdefault((a, b), Link())

    def _pairs(self, among: Iterable[Host] | None) -> list[tuple[Host, Host]]:
        hosts = [h for h in (self.hosts if among is None else among)]
        return [(a, b) for a in hosts for b in hosts if a != b]

    def set_links(self, *, delay_ms: float | None = None, loss: float | None = None,
                  among: Iterable[Host] | None = None) -> None:
        """Set the delay and/or loss of every directed link among ``among`` (default: all hosts)."""
        if delay_ms is not None and not 0 <= delay_ms <= 10_000:
            raise ValueError(f"delay_ms must be 0..10000, got {delay_ms}")
        if loss is not None and not 0 <= loss < 1:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        for a, b in self._pairs(among):
            link = self.link(a, b)
            link.delay_ms = link.delay_ms if delay_ms is None else float(delay_ms)
            link.loss = link.loss if loss is None else float(loss)
        self.apply()

    def partition(self, *groups: Iterable[Host]) -> None:
        """Cut every link between hosts of different groups (a host in no group, e.g. the GCS, keeps its links)."""
        member = {h: i for i, g in enumerate(groups) for h in g}
        for a, b in self._pairs(None):
            self.link(a, b).cut = a in member and b in member and member[a] != member[b]
        self.apply()

    def heal(self) -> None:
        """Remove every cut (delays and losses stay)."""
        for link in self.links.values():
            link.cut = False
        self.apply()

    def apply(self) -> None:
        """Bring every namespace's delayer and filter table in line with :attr:`links`."""
        for host in self.hosts:
            delays = {self.addr(b): l.delay_ms for (a, b), l in self.links.items() if a == host and l.delay_ms > 0}
            self._delays(host, delays)
            _run(self.exec_argv(host, ["iptables-restore"]), stdin=self._table(host))

    def _table(self, host: Host) -> str:
        lines = ["*filter", ":INPUT ACCEPT [0:0]", ":FORWARD ACCEPT [0:0]", ":OUTPUT ACCEPT [0:0]"]
        for (a, b), l in sorted(self.links.items(), key=lambda kv: str(kv[0])):
            if b == host and l.cut:
                lines.append(f"-A INPUT -s {self.addr(a)} -j DROP")
            elif b == host and l.loss > 0:
                lines.append(f"-A INPUT -s {self.addr(a)} -m statistic --mode random --probability {l.loss:.4f} -j DROP")
            if a == host and l.delay_ms > 0:
                lines.append(f"-A OUTPUT -d {self.addr(b)} -j NFQUEUE --queue-num 0")
        return "\n".join(lines + ["COMMIT", ""])

    def _delays(self, host: Host, delays: dict[str, float]) -> None:
        """Write ``host``'s delay map and make its delayer (started on first need) read it."""
        assert self._tmp is not None, "open() first"
        path = self._tmp / f"delays-{host}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(delays))
        tmp.replace(path)  # atomic: the delayer never reads half a file
        proc = self._delayers.get(host)
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGHUP)
            return
        if not delays:
            return
        proc = subprocess.Popen(self.exec_argv(host, [sys.executable, "-m", "sitl.fleet.delayer", "--config", str(path)]),
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=dict(os.environ), start_new_session=True, preexec_fn=die_with_parent())
        self._delayers[host] = proc
        line = proc.stdout.readline() if proc.stdout else ""
        if line.strip() != "ready":
            raise NetnsError(f"the delayer of {self.ns(host)} did not start: {line.strip()} {proc.stdout.read() if proc.stdout else ''}")

    # ------------------------------------------------------------ measuring what we injected

    def udp_rtt_ms(self, a: Host, b: Host, *, count: int = 20, port: int = 9999,
                   timeout: float = 1.0) -> list[float]:
        """Round trips (ms) of ``count`` UDP pings from ``a`` to an echo in ``b``; lost ones are left out."""
        echo = subprocess.Popen(self.exec_argv(b, [sys.executable, "-c", _ECHO, self.addr(b), str(port), str(count)]),
                                stdout=subprocess.PIPE, text=True)
        try:
            assert echo.stdout is not None
            echo.stdout.readline()  # "bound"
            out = _run(self.exec_argv(a, [sys.executable, "-c", _PING, self.addr(b), str(port), str(count), str(timeout)]))
        finally:
            echo.kill()
            echo.wait(5)
        return [float(x) for x in out.split()]


_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind((sys.argv[1], int(sys.argv[2]))); s.settimeout(10)
print("bound", flush=True)
for _ in range(int(sys.argv[3])):
    try:
        data, peer = s.recvfrom(64)
    except socket.timeout:
        break
    s.sendto(data, peer)
"""

_PING = """
import socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.settimeout(float(sys.argv[4]))
for i in range(int(sys.argv[3])):
    t0 = time.monotonic(); s.sendto(str(i).encode(), (sys.argv[1], int(sys.argv[2])))
    try:
        while s.recv(64) != str(i).encode():
            pass
        print(f"{(time.monotonic() - t0) * 1000:.2f}")
    except socket.timeout:
        pass
"""
