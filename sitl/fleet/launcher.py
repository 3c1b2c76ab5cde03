"""Launch a fleet on localhost: N ``sitl`` vehicles and N ``agentd`` daemons, real processes.

Used by ``make demo``, the multi-process fleet tests and the benchmarks. Every
process gets the same clock epoch and speedup; daemon ``i`` listens for Zenoh
peers on ``tcp/127.0.0.1:<zenoh_base + i>`` and connects to every lower id
(so each pair is linked once, peer to peer, no gossip, no router). MAVLink ports are the
PX4-style defaults derived from the id. Logs go to ``workdir/logs``.

With ``netns`` (a :class:`sitl.fleet.netns.Netns` already open) each vehicle's sitl
and agentd run inside that vehicle's namespace instead: Zenoh listens on the
namespace's bridge address (port :data:`NETNS_ZENOH_PORT`) and connects to the
peers' addresses, MAVLink stays on the namespace's own loopback with the
PX4-style ports, and status queries go out from the GCS namespace.

With ``identity`` (the default) every vehicle of the mission gets an Ed25519
key pair in ``workdir/identity/``, each daemon its private key
(``--vehicle-key``), and the daemons and sitls a derived copy of the mission
listing the public keys (``workdir/<stem>-identity.yaml``; ``fleet.mission``
then names it, ``fleet.source_mission`` the file given, which stays untouched):
every peer message is signed and checked, as docs/PROTOCOL.md ("Vehicle
identity") describes. ``identity=False`` runs plain unsigned links.
"""

from __future__ import annotations

import asyncio
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    from sitl.fleet.netns import Netns

NETNS_ZENOH_PORT = 7447


def free_port_base(count: int, start: int = 17400, stop: int = 30000) -> int:
    """A base port such that base+1..base+count are free TCP ports on 127.0.0.1."""
    for base in range(start, stop, count + 7):
        ok = True
        for i in range(1, count + 1):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", base + i))
                except OSError:
                    ok = False
                    break
        if ok:
            return base
    raise RuntimeError("no free port range for the fleet's Zenoh endpoints")


def udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal a process gets when the thread that forked it dies
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` that has the child get SIGTERM when its launcher dies (Linux; None elsewhere).

    A fleet's processes each run in their own session (so that a terminal's Ctrl-C reaches the launcher, which
    stops them in order), so nothing else stops them when the launcher itself is killed (SIGKILL, a test
    runner's or a shell's timeout): they flew on, holding their ports and two cores, until someone found them.
    The signal is tied to the launching *thread*: start fleets from a thread that outlives them.
    """
    if _LIBC is None:
        return None
    parent, prctl, sigterm = os.getpid(), _LIBC.prctl, int(signal.SIGTERM)  # looked up here, not in the child

    def arm() -> None:  # runs in the child between fork and exec: no imports, logging or locks
        prctl(PR_SET_PDEATHSIG, sigterm, 0, 0, 0)
        if os.getppid() != parent:  # the launcher died before the prctl took effect
            os._exit(1)

    return arm


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports on 127.0.0.1 that are free right now."""
    socks, ports = [], []
    for _ in range(count):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


@dataclass
class Fleet:
    """A running localhost fleet; use as a context manager so every process is stopped."""

    mission: Path
    workdir: Path
    vehicles: list[int]
    speedup: float = 5.0
    fleet: str = "demo"
    clock_epoch: float = field(default_factory=time.time)
    zenoh_base: int = 0
    agentd_args: dict[int, list[str]] = field(default_factory=dict)
    common_agentd_args: list[str] = field(default_factory=list)
    sitl_args: list[str] = field(default_factory=list)
    trusted_keys: Path | None = None
    default_ports: bool = False  # True: PX4-style 14580+N / 14540+N; False: free ports picked at start
    mav_ports: dict[int, tuple[int, int]] = field(default_factory=dict)  # vid -> (sitl port, onboard port)
    netns: "Netns | None" = None  # each vehicle in its own namespace (see the module docstring)
    identity: bool = True  # per-vehicle keys: every peer message signed and checked (see the module docstring)
    source_mission: Path | None = None  # the mission file given (``mission`` is its keyed copy with identity on)
    sitl: dict[int, subprocess.Popen[bytes]] = field(default_factory=dict)
    agents: dict[int, subprocess.Popen[bytes]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        (self.workdir / "logs").mkdir(exist_ok=True)
        if self.source_mission is None:
            self.source_mission = self.mission
            if self.identity:
                self.mission = self.with_keys(self.mission)
        if not self.zenoh_base and self.netns is None:
            self.zenoh_base = free_port_base(max(self.vehicles) + 1)
        if not self.mav_ports:
            if self.default_ports or self.netns is not None:  # a namespace has a loopback of its own
                self.mav_ports = {v: (14580 + v, 14540 + v) for v in self.vehicles}
            else:
                ports = free_udp_ports(2 * len(self.vehicles))
                self.mav_ports = {v: (ports[2 * i], ports[2 * i + 1]) for i, v in enumerate(self.vehicles)}

    def key_file(self, vid: int) -> Path:
        """Vehicle ``vid``'s private key (with identity on)."""
        return self.workdir / "identity" / f"vehicle-{vid}.key"

    def with_keys(self, source: Path) -> Path:
        """A copy of mission ``source`` listing each vehicle's public key (``workdir/<stem>-identity.yaml``).

        The key pairs are made once per workdir and reused, so every mission a
        test hands this fleet (a restart's, an upload's) lists the same keys.
        """
        import yaml

        from agentd.model.template import load_mission, mission_to_dict
        from agentd.security import generate_keypair, load_signing_key, public_raw

        mission = load_mission(source)
        keys = {}
        for v in mission.vehicles:
            if not self.key_file(v.id).exists():
                generate_keypair(self.key_file(v.id).parent, f"vehicle-{v.id}")
            keys[v.id] = public_raw(load_signing_key(self.key_file(v.id)).public)
        keyed = replace(mission, vehicles=tuple(replace(v, key=keys[v.id]) for v in mission.vehicles))
        path = self.workdir / f"{source.stem}-identity.yaml"
        path.write_text(f"# {source.name} with a key per vehicle (sitl.fleet.Fleet, identity on)\n"
                        + yaml.safe_dump(mission_to_dict(keyed), sort_keys=False))
        return path

    def endpoint(self, vid: int) -> str:
        if self.netns is not None:
            return f"tcp/{self.netns.addr(vid)}:{NETNS_ZENOH_PORT}"
        return f"tcp/127.0.0.1:{self.zenoh_base + vid}"

    def state_dir(self, vid: int) -> Path:
        return self.workdir / f"state-{vid}"

    def _spawn(self, name: str, argv: list[str], vid: int | None = None) -> subprocess.Popen[bytes]:
        log = open(self.workdir / "logs" / f"{name}.log", "ab")
        if self.netns is not None and vid is not None:
            argv = self.netns.exec_argv(vid, argv)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, preexec_fn=die_with_parent())

    def start_sitl(self, vid: int) -> None:
        argv = [sys.executable, "-m", "sitl.cli", "--id", str(vid), "--mission", str(self.mission),
                "--speedup", str(self.speedup), "--clock-epoch", repr(self.clock_epoch),
                "--port", str(self.mav_ports[vid][0]), "--onboard-port", str(self.mav_ports[vid][1]), *self.sitl_args]
        self.sitl[vid] = self._spawn(f"sitl-{vid}", argv, vid)

    def start_agent(self, vid: int, *, with_mission: bool = True) -> None:
        """Start daemon ``vid``; ``with_mission=False`` leaves it to its state dir (or its peers)."""
        # Each pair is dialed from one side only (the higher id dials the lower): two links in one Zenoh
        # transport keep a peer across a cut "alive" ~10 s instead of one lease (zenoh_transport).
        peers = [a for v in self.vehicles if v < vid for a in ("--connect", self.endpoint(v))]
        mission = ["--mission", str(self.mission)] if with_mission else []
        argv = [sys.executable, "-m", "agentd.cli", "--id", str(vid), "--fleet", self.fleet, *mission,
                "--state-dir", str(self.state_dir(vid)),
                "--speedup", str(self.speedup), "--clock-epoch", repr(self.clock_epoch),
                "--mavlink", f"udpin:127.0.0.1:{self.mav_ports[vid][1]}",
                "--listen", self.endpoint(vid), *peers, *self.common_agentd_args, *self.agentd_args.get(vid, [])]
        if self.trusted_keys is not None:
            argv += ["--trusted-keys", str(self.trusted_keys)]
        if self.identity:
            argv += ["--vehicle-key", str(self.key_file(vid))]
        self.agents[vid] = self._spawn(f"agentd-{vid}", argv, vid)

    def start(self) -> "Fleet":
        for vid in self.vehicles:
            self.start_sitl(vid)
        for vid in self.vehicles:
            self.start_agent(vid)
        return self

    def mission_time(self) -> float:
        return (time.time() - self.clock_epoch) * self.speedup

    @staticmethod
    def _terminate(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> int | None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(2.0)
        return proc.returncode

    def stop_agent(self, vid: int, *, kill: bool = False) -> int | None:
        proc = self.agents.pop(vid)
        if kill:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
            return proc.returncode
        return self._terminate(proc)

    def stop(self) -> dict[str, int | None]:
        codes: dict[str, int | None] = {}
        for vid in list(self.agents):
            codes[f"agentd-{vid}"] = self.stop_agent(vid)
        for vid, proc in list(self.sitl.items()):
            codes[f"sitl-{vid}"] = self._terminate(proc)
        self.sitl.clear()
        return codes

    def __enter__(self) -> "Fleet":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def log(self, name: str) -> str:
        path = self.workdir / "logs" / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""


async def query_status(fleet: "Fleet", *, timeout: float = 1.0) -> dict[int, dict]:  # type: ignore[type-arg]
    """Ask every daemon of ``fleet`` for its status over Zenoh (a client-side peer session)."""
    if fleet.netns is not None:
        return await asyncio.to_thread(_query_status_netns, fleet, timeout)
    from agentd import wire
    from agentd.transport.keys import Keys
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    cfg = make_config(listen=["tcp/127.0.0.1:0"], connect=[fleet.endpoint(v) for v in fleet.vehicles])
    transport = await ZenohTransport.open(cfg)
    try:
        replies = await transport.query(Keys(fleet.fleet).status(), timeout=timeout)
    finally:
        await transport.close()
    out: dict[int, dict] = {}  # type: ignore[type-arg]
    for _, payload in replies:
        msg = wire.decode(payload)
        if isinstance(msg, wire.StatusReply):
            out[msg.vehicle] = msg.status
    return out


async def listen_states(fleet: "Fleet", vehicle: int, *, enough: Callable[[list[Any]], bool],
                        timeout: float) -> list[Any]:
    """The states ``vehicle`` publishes, heard by a fresh peer session until ``enough(heard)`` or ``timeout`` s."""
    from agentd import wire
    from agentd.transport.keys import Keys
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    heard: list[Any] = []
    transport = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"], connect=[fleet.endpoint(vehicle)]))
    sub = transport.subscribe(Keys(fleet.fleet).state(vehicle), lambda key, payload: heard.append(wire.decode(payload)))
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not enough(heard):
            await asyncio.sleep(0.2)
    finally:
        sub.close()
        await transport.close()
    return heard


def _query_status_netns(fleet: "Fleet", timeout: float) -> dict[int, dict]:  # type: ignore[type-arg]
    """``gcs status --json`` run in the GCS namespace (the test process cannot reach the bridge)."""
    assert fleet.netns is not None
    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    argv = fleet.netns.exec_argv("gcs", [sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect,
                                         "status", "--json", "--timeout", str(timeout)])
    r = subprocess.run(argv, capture_output=True, text=True, timeout=timeout + 30)
    if r.returncode != 0:
        return {}
    try:
        return {int(s["vehicle"]): s for s in json.loads(r.stdout) if isinstance(s, dict) and "vehicle" in s}
    except (ValueError, TypeError):
        return {}
