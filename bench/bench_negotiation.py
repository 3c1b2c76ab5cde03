"""Decision-epoch latency of the real daemons, phase by phase, against a raw Zenoh ping-pong of the same run.

For each fleet size (default 4, 8, 16) the bench starts that many ``sitl`` +
``agentd`` processes on 127.0.0.1 (sitl.fleet.Fleet: real Zenoh, real MAVLink,
the example mission's targets with the fleet's vehicles added), waits until
every daemon sees every peer, lets them fly for ``--seconds`` and reads each
daemon's ``epoch_trace`` from its status reply (agentd/daemon/negotiation.py,
``EpochTrace``; docs/PROTOCOL.md "status"). Only epochs that began after the
whole fleet was meshed are counted.

What is measured (all in each daemon's own ``time.monotonic()``; a peer's
publication instant comes from its ``sent_at`` on the shared wall clock):

* ``epoch_ms``: ``negotiate()`` began -> the outcome (the old
  ``negotiation_ms`` figure). With the patrol negotiator this is one exchange,
  but it is dominated by waiting for peers whose epoch timers fired later:
  the processes' epoch ticks are skewed by scheduling (``tick_lag_ms``) and a
  daemon that ticks first waits for the last one to publish;
* ``exchange_ms`` (the headline): ``epoch_ms`` minus the time spent waiting
  for peers that had not yet published (``max(0, skew_ms)``), i.e. the
  daemon's own work plus, from the last publication in the fleet (its own or
  a peer's), the flight, the thread -> loop hand-off, the handler, the
  wake-up and the decision. A round that timed out keeps its whole wait;
* the phases: ``tick_lag`` (epoch start on the shared clock -> negotiate),
  ``begin`` (-> own proposal handed to the transport), ``publish`` (wire
  conversion, encode, Zenoh put), ``skew`` (last peer's publication - ours),
  ``last_flight`` (that proposal's publication -> Zenoh's thread), ``handoff``
  (Zenoh's thread -> our handler on the loop), ``handler`` (decode,
  validation, conversion), ``wake`` (last proposal in the inbox -> the
  negotiation resumed), ``decide`` (-> outcome).

The raw baseline, in the same run, right before each fleet size: two Python
processes, each one Zenoh session configured as agentd's are (peer mode,
multicast scouting and gossip off, tcp on 127.0.0.1: agentd's make_config),
ping-pong a proposal-sized payload from Zenoh callback to Zenoh callback
(no asyncio). The same ping-pong through agentd's ZenohTransport (the asyncio
hand-off on both sides) is measured too, and the raw one once more while the
fleet is flying (the fleet's own load). The printed ratio is

    exchange p99 / (exchanges per epoch x raw round-trip p99, idle, same run)

so the figure holds on a noisy machine. Writes bench/results/negotiation.json
and bench/results/negotiation_fleet_size.png (latency against fleet size).

    .venv/bin/python bench/bench_negotiation.py [--sizes 4,8,16] [--seconds 25] [--speedup 5] [--speedup-16 2]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd.daemon.negotiation import TRACE_FIELDS  # noqa: E402

RESULTS = ROOT / "bench" / "results"
PHASES = ("tick_lag_ms", "timer_ms", "begin_ms", "publish_ms", "skew_ms", "last_flight_ms", "handoff_ms", "handoff_max_ms",
          "handler_ms", "wake_ms", "decide_ms", "wait_ms", "epoch_ms", "exchange_ms")
PING_KEY, PONG_KEY = "bench/pingpong/ping", "bench/pingpong/pong"


def pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, max(0, int(round(q * (len(v) - 1)))))]


def summary(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0}
    return {"n": len(values), "p50_ms": round(pct(values, 0.5), 3), "p90_ms": round(pct(values, 0.9), 3),
            "p99_ms": round(pct(values, 0.99), 3), "max_ms": round(max(values), 3),
            "mean_ms": round(sum(values) / len(values), 3)}


# ------------------------------------------------------------------ the raw ping-pong (child processes)

def _config(port: int, connect: int | None):
    from agentd.transport.zenoh_transport import make_config

    return make_config(listen=[f"tcp/127.0.0.1:{port}"],
                       connect=[f"tcp/127.0.0.1:{connect}"] if connect is not None else [])


def child_raw(role: str, port: int, peer: int | None, count: int, size: int, gap: float) -> None:
    """Zenoh callbacks only: the ponger answers each ping from its callback; the pinger times the round trip."""
    import zenoh

    session = zenoh.open(_config(port, peer))
    body = b"x" * size
    if role == "pong":
        pub = session.declare_publisher(PONG_KEY, express=True)
        session.declare_subscriber(PING_KEY, lambda s: pub.put(s.payload.to_bytes()))
        sys.stdout.write("ready\n")
        sys.stdout.flush()
        sys.stdin.read()  # until the parent closes our stdin
        session.close()
        return
    pub = session.declare_publisher(PING_KEY, express=True)
    got = threading.Event()
    session.declare_subscriber(PONG_KEY, lambda s: got.set())
    rtt: list[float] = []
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline:  # until the link is up: the first pong answered
        got.clear()
        pub.put(body)
        if got.wait(0.1):
            break
    for _ in range(count + 20):
        got.clear()
        t0 = time.perf_counter()
        pub.put(body)
        if got.wait(1.0):
            rtt.append((time.perf_counter() - t0) * 1e3)
        time.sleep(gap)
    print(json.dumps(rtt[20:]))
    session.close()


async def child_transport(role: str, port: int, peer: int | None, count: int, size: int, gap: float) -> None:
    """The same through agentd's ZenohTransport: every sample crosses Zenoh's thread -> the asyncio loop."""
    from agentd.transport.zenoh_transport import ZenohTransport

    t = await ZenohTransport.open(_config(port, peer))
    body = b"x" * size
    loop = asyncio.get_running_loop()
    if role == "pong":
        t.subscribe(PING_KEY, lambda k, p: loop.create_task(t.publish(PONG_KEY, p)))
        print("ready", flush=True)
        await asyncio.to_thread(sys.stdin.read)
        await t.close()
        return
    waiter: list[asyncio.Future] = []
    t.subscribe(PONG_KEY, lambda k, p: waiter and not waiter[0].done() and waiter[0].set_result(None))
    rtt: list[float] = []
    for i in range(count + 20 + 150):
        waiter[:] = [loop.create_future()]
        t0 = time.perf_counter()
        await t.publish(PING_KEY, body)
        try:
            await asyncio.wait_for(waiter[0], 1.0 if rtt or i >= 150 else 0.1)
            rtt.append((time.perf_counter() - t0) * 1e3)
        except TimeoutError:
            pass
        await asyncio.sleep(gap)
    print(json.dumps(rtt[20:]))
    await t.close()


def ping_pong(kind: str, count: int, size: int, gap: float = 0.002) -> dict[str, Any]:
    """Round trips between two fresh processes (``kind``: raw or transport); milliseconds."""
    from sitl.fleet import free_port_base

    base = free_port_base(2)
    pong = subprocess.Popen([sys.executable, __file__, "--child", kind, "pong", str(base), "-", str(count), str(size),
                             str(gap)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert pong.stdout is not None and pong.stdout.readline().strip() == "ready"
        ping = subprocess.run([sys.executable, __file__, "--child", kind, "ping", str(base + 1), str(base), str(count),
                               str(size), str(gap)], capture_output=True, text=True, timeout=120)
        rtt = json.loads(ping.stdout.strip().splitlines()[-1]) if ping.returncode == 0 else []
    finally:
        if pong.stdin is not None:
            pong.stdin.close()
        try:
            pong.wait(10)
        except subprocess.TimeoutExpired:
            pong.kill()
            pong.wait(5)
    return {"kind": kind, "payload_bytes": size, "gap_s": gap, "round_trip": summary(rtt)}


def run_child(args: list[str]) -> None:
    kind, role, port, peer, count, size, gap = args
    peer_port = None if peer == "-" else int(peer)
    if kind == "raw":
        child_raw(role, int(port), peer_port, int(count), int(size), float(gap))
    else:
        asyncio.run(child_transport(role, int(port), peer_port, int(count), int(size), float(gap)))


# ------------------------------------------------------------------ the fleet

def mission_for(n: int, dest: Path) -> Path:
    """The example mission's field and targets with vehicles 1..n (homes on a 30 m grid)."""
    import yaml

    data = yaml.safe_load((ROOT / "deploy" / "missions" / "example.yaml").read_text())
    data["vehicles"] = [{"id": i + 1, "home": [30 + 30 * (i % 4), 30 + 30 * (i // 4)]} for i in range(n)]
    path = dest / f"example-{n}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def mission_epoch_s(path: Path) -> float:
    """The decision epoch (mission seconds) of a mission file."""
    from agentd.model.template import load_mission

    return float(load_mission(path).epoch_s)


def proposal_bytes(n: int) -> int:
    """The size of one of this mission's patrol proposals on the wire (a committed visit and the next one)."""
    from agentd import wire

    visits = (wire.Visit(target="north-end", eta=1234.0), wire.Visit(target="market", eta=1290.0))
    return len(wire.encode(wire.Proposal(vehicle=n, epoch=600, round=1, revision=1, committed="north-end",
                                         itinerary=visits, utility=0.0123, sent_at=1200.5, taking=True)))


def status_of(fleet, timeout: float = 3.0) -> dict[int, dict]:
    from sitl.fleet import query_status

    return asyncio.run(query_status(fleet, timeout=timeout))


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc), None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fly(n: int, seconds: float, speedup: float, workdir: Path, loaded_pings: int, size: int,
        agentd_args: tuple[str, ...] = (), tag: str = "", identity: bool = True) -> dict[str, Any]:
    """``identity``: every peer message signed and checked (the launcher's default; bench_identity.py compares)."""
    from sitl.fleet import Fleet

    fleet = Fleet(mission=mission_for(n, workdir), workdir=workdir / f"fleet-{n}{tag}", vehicles=list(range(1, n + 1)),
                  speedup=speedup, common_agentd_args=list(agentd_args), identity=identity)
    t0 = time.monotonic()
    out: dict[str, Any] = {"daemons": n, "speedup": speedup, "seconds": seconds, "agentd_args": list(agentd_args),
                           "identity": identity}
    with fleet:
        meshed_epoch = None
        while time.monotonic() - t0 < 90 + 4 * n:
            time.sleep(2.0)
            st = status_of(fleet, timeout=2.0)
            meshed = sum(1 for s in st.values() if len(s.get("peers_alive", [])) == n - 1)
            print(f"  [{n:2d} daemons] +{time.monotonic() - t0:5.1f} s starting: {len(st)}/{n} answer, "
                  f"{meshed}/{n} see every peer", flush=True)
            if len(st) == n and meshed == n:
                meshed_epoch = max(s["epoch"] for s in st.values())
                break
        if meshed_epoch is None:
            out["error"] = "the fleet did not mesh"
            return out
        out["startup_s"] = round(time.monotonic() - t0, 1)
        start = time.monotonic()
        cpu0 = {v: cpu_seconds(p.pid) for v, p in fleet.agents.items()}
        loaded = None
        while (left := seconds - (time.monotonic() - start)) > 0:
            if loaded is None and loaded_pings and time.monotonic() - start > seconds / 3:
                print(f"  [{n:2d} daemons] raw ping-pong while the fleet flies ...", flush=True)
                loaded = ping_pong("raw", loaded_pings, size)
                continue
            time.sleep(min(4.0, left))
            alive = sum(p.poll() is None for p in [*fleet.agents.values(), *fleet.sitl.values()])
            print(f"  [{n:2d} daemons] +{time.monotonic() - start:5.1f}/{seconds:.0f} s flying, "
                  f"{alive}/{2 * n} processes up", flush=True)
        cpu1 = {v: cpu_seconds(p.pid) for v, p in fleet.agents.items()}
        window = time.monotonic() - start
        st = status_of(fleet, timeout=4.0)
    out["raw_under_fleet_load"] = loaded
    # What one vehicle's computer would spend: each daemon's CPU over the window (its own work, whoever else
    # shares this machine), per wall second and per epoch. On 2 cores shared by 2n processes this, not the
    # latency, is the figure that carries over to a fleet with a computer per vehicle.
    used = [cpu1[v] - cpu0[v] for v in cpu0 if cpu0[v] is not None and cpu1.get(v) is not None]
    if used and window > 0:
        epoch_wall = mission_epoch_s(workdir / f"example-{n}.yaml") / speedup
        per_s = sum(used) / len(used) / window
        machine_share = sum(used) / window / (os.cpu_count() or 1)
        out["agentd_cpu"] = {"percent_of_a_core": round(100 * per_s, 2),
                             "ms_per_epoch": round(1000 * per_s * epoch_wall, 2), "epoch_wall_s": epoch_wall,
                             "fleet_percent_of_machine": round(100 * machine_share, 1)}
    rows: list[dict[str, Any]] = []
    kinds = set()
    for vid, s in st.items():
        tr = s.get("epoch_trace") or {}
        fields = tr.get("fields", list(TRACE_FIELDS))
        kinds.add(s.get("negotiator"))
        for r in tr.get("epochs", []):
            row = dict(zip(fields, r))
            if row["epoch"] > meshed_epoch + 1:  # skip the epoch in progress when the fleet meshed
                rows.append(row)
    out["negotiator"] = sorted(k for k in kinds if k)
    out["answered"] = len(st)
    out["epochs_counted"] = len(rows)
    out["rounds_timed_out_in_window"] = sum(1 for r in rows if r["heard"] is not None and r["heard"] < r["peers"])
    out["rounds_timed_out_counter"] = {v: s["counters"].get("rounds_timed_out") for v, s in st.items()}
    out["peers_short"] = sum(1 for r in rows if r["peers"] < n - 1)  # epochs that planned without every peer
    out["phases"] = {ph: summary([r[ph] for r in rows if r.get(ph) is not None]) for ph in PHASES}
    return out


# ------------------------------------------------------------------ the report

def add_ratios(res: dict[str, Any]) -> None:
    """exchange p99 / (exchanges x raw round-trip p99) and epoch p99 / raw p99, when both were measured."""
    raw = res.get("raw_idle", {}).get("round_trip", {})
    if "phases" not in res or not res["phases"]["exchange_ms"].get("n") or not raw.get("n"):
        return
    exchanges = 1 if res["negotiator"] == ["patrol"] else None  # DSA: N_neg + 1, not read from the status
    res["exchanges_per_epoch"] = exchanges
    res["ratio_exchange_p99_over_raw_p99"] = round(res["phases"]["exchange_ms"]["p99_ms"] / ((exchanges or 1) * raw["p99_ms"]), 2)
    res["ratio_epoch_p99_over_raw_p99"] = round(res["phases"]["epoch_ms"]["p99_ms"] / raw["p99_ms"], 2)


def print_size(res: dict[str, Any]) -> None:
    if "error" in res:
        print(f"{res['daemons']} daemons: {res['error']}")
        return
    extra = f", agentd {' '.join(res['agentd_args'])}" if res.get("agentd_args") else ""
    print(f"\n{res['daemons']} daemons{extra} (speedup {res['speedup']:g}, negotiator {','.join(res['negotiator'])}): "
          f"{res['epochs_counted']} epochs, rounds timed out {res['rounds_timed_out_in_window']}, "
          f"epochs planned without every peer {res['peers_short']}")
    print(f"  {'phase':16s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s} {'mean':>8s}  (ms)")
    for ph, s in res["phases"].items():
        if s.get("n"):
            print(f"  {ph.removesuffix('_ms'):16s} {s['p50_ms']:8.3f} {s['p90_ms']:8.3f} {s['p99_ms']:8.3f} "
                  f"{s['max_ms']:8.3f} {s['mean_ms']:8.3f}")
    if res.get("agentd_cpu"):
        c = res["agentd_cpu"]
        print(f"  agentd CPU: {c['percent_of_a_core']:.2f}% of a core each, {c['ms_per_epoch']:.2f} ms per epoch "
              f"({c['epoch_wall_s']:g} s wall); all {res['daemons']} daemons: {c['fleet_percent_of_machine']:.1f}% "
              f"of this machine")
    raw = res["raw_idle"]["round_trip"]
    print(f"  raw Zenoh ping-pong (idle, before this size): p50 {raw['p50_ms']:.3f} ms p99 {raw['p99_ms']:.3f} ms; "
          f"through ZenohTransport: p50 {res['transport_idle']['round_trip']['p50_ms']:.3f} ms "
          f"p99 {res['transport_idle']['round_trip']['p99_ms']:.3f} ms")
    if res.get("raw_under_fleet_load"):
        lr = res["raw_under_fleet_load"]["round_trip"]
        print(f"  raw Zenoh ping-pong while the fleet flies: p50 {lr['p50_ms']:.3f} ms p99 {lr['p99_ms']:.3f} ms")
    if "ratio_exchange_p99_over_raw_p99" in res:
        print(f"  exchange p99 / (exchanges x raw p99) = {res['ratio_exchange_p99_over_raw_p99']:.2f}; "
              f"epoch p99 / raw p99 = {res['ratio_epoch_p99_over_raw_p99']:.2f}")


def plot(results: dict[str, Any], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no PNG")
        return
    sizes = [int(k) for k, v in results.items() if "phases" in v]
    if not sizes:
        return
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for ph, style, label in (("exchange_ms", "o-", "exchange (epoch minus skew wait)"),
                             ("epoch_ms", "s--", "epoch (negotiate -> outcome)")):
        for q, alpha in (("p99_ms", 1.0), ("p50_ms", 0.5)):
            ax.plot(sizes, [results[str(n)]["phases"][ph][q] for n in sizes], style, alpha=alpha,
                    label=f"{label}, {q.removesuffix('_ms')}")
    ax.plot(sizes, [results[str(n)]["raw_idle"]["round_trip"]["p99_ms"] for n in sizes], "k:",
            label="raw Zenoh round trip p99 (same run)")
    ax.axhline(5.0, color="tab:green", lw=0.8, ls="-.", label="target 4 daemons, p99")
    ax.axhline(15.0, color="tab:red", lw=0.8, ls="-.", label="target 16 daemons, p99")
    ax.set_xlabel("daemons in the fleet")
    ax.set_ylabel("ms")
    ax.set_xticks(sizes)
    ax.set_title("Decision-epoch latency against fleet size (patrol, 127.0.0.1)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        run_child(sys.argv[2:])
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="4,8,16", help="fleet sizes, comma-separated")
    p.add_argument("--seconds", type=float, default=25.0, help="measured flight per size (after the fleet meshed)")
    p.add_argument("--speedup", type=float, default=5.0, help="clock speedup (epoch 2 s of mission time)")
    p.add_argument("--speedup-16", type=float, default=2.0, help="speedup for fleets above 8 (2 cores: lighter)")
    p.add_argument("--pings", type=int, default=1000, help="round trips per ping-pong")
    p.add_argument("--json", type=Path, default=RESULTS / "negotiation.json")
    p.add_argument("--png", type=Path, default=RESULTS / "negotiation_fleet_size.png")
    args = p.parse_args()
    from importlib.metadata import version

    sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    size = proposal_bytes(max(sizes))
    report: dict[str, Any] = {
        "python": platform.python_version(), "eclipse_zenoh": version("eclipse-zenoh"),
        "cpus": len(os.sched_getaffinity(0)), "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
        "proposal_bytes": size, "definition": {
            "epoch_ms": "negotiate() began -> outcome",
            "exchange_ms": "epoch_ms minus the wait for peers that had not yet published (max(0, skew) per round)",
            "ratio": "exchange p99 / (exchanges per epoch x raw Zenoh round-trip p99, idle, measured just before)"},
        "issue_before": {"epoch_p99_ms": 29.6, "epoch_p50_ms": 16.1, "raw_p50_ms": [0.12, 0.14],
                         "raw_p99_ms": [0.2, 0.3]},
        "sizes": {}}
    t_all = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            print(f"[{n} daemons] raw Zenoh ping-pong, {args.pings} round trips of {size} B ...", flush=True)
            raw = ping_pong("raw", args.pings, size)
            print(f"[{n} daemons] the same through ZenohTransport (asyncio hand-off both sides) ...", flush=True)
            via = ping_pong("transport", args.pings, size)
            speedup = args.speedup if n <= 8 else args.speedup_16
            print(f"[{n} daemons] starting {n} sitl + {n} agentd (speedup {speedup:g}) ...", flush=True)
            res = fly(n, args.seconds, speedup, Path(tmp), args.pings // 2, size)
            res["raw_idle"], res["transport_idle"] = raw, via
            add_ratios(res)
            report["sizes"][str(n)] = res
            print_size(res)
    report["wall_s"] = round(time.monotonic() - t_all, 1)
    four = report["sizes"].get("4", {})
    if "phases" in four:  # the summary table's figures (bench/summary.py)
        report["headline"] = {"exchange_p99_ms_4": four["phases"]["exchange_ms"]["p99_ms"],
                              "exchange_p50_ms_4": four["phases"]["exchange_ms"]["p50_ms"],
                              "epoch_p99_ms_4": four["phases"]["epoch_ms"]["p99_ms"],
                              "raw_p99_ms_4": four["raw_idle"]["round_trip"]["p99_ms"],
                              "ratio_4": four.get("ratio_exchange_p99_over_raw_p99"),
                              "cpu_ms_per_epoch_4": four.get("agentd_cpu", {}).get("ms_per_epoch")}
    big = report["sizes"].get("16", {})
    if "phases" in big:
        report.setdefault("headline", {}).update(
            exchange_p99_ms_16=big["phases"]["exchange_ms"]["p99_ms"], epoch_p99_ms_16=big["phases"]["epoch_ms"]["p99_ms"],
            cpu_ms_per_epoch_16=big.get("agentd_cpu", {}).get("ms_per_epoch"),
            timed_out_16=big["rounds_timed_out_in_window"], ratio_16=big.get("ratio_exchange_p99_over_raw_p99"))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    plot(report["sizes"], args.png)
    print(f"\nwrote {args.json} and {args.png} in {report['wall_s']:.0f} s")
    return 0 if all("phases" in r for r in report["sizes"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
