"""``make demo``: a 4-vehicle fleet on localhost, live status, then a report and a map.

Four ``sitl`` vehicles and four ``agentd`` daemons (real processes, Zenoh peer
to peer on 127.0.0.1, MAVLink over UDP) fly ``deploy/missions/example.yaml``
faster than real time, and ``gcs serve`` shows them live in a browser (its URL
is printed; ``--serve-listen`` moves it, ``--no-serve`` leaves it out). Halfway through, the operator (a signed ``gcs`` command)
adds a no-fly zone; the fleet reroutes around it. Vehicle identity is on (the
launcher's default): each vehicle has its own key pair and signs every
proposal, state and observation, checked by its peers against the mission's
keys (docs/PROTOCOL.md, "Vehicle identity"). At the end every process is
stopped and the section 5.3 metrics are computed from the vehicles' own
observation logs: ``out/demo/report.md``, ``report.json`` and ``map.png``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import shutil
import subprocess
import sys
import time
from pathlib import Path

from sitl.fleet.launcher import Fleet, query_status

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "deploy" / "missions" / "example.yaml"
NFZ = "300,430 380,430 380,470 300,470"


def _line(vid: int, st: dict) -> str:  # type: ignore[type-arg]
    c = st.get("counters", {})
    pos = st.get("position")
    where = f"({pos[0]:6.0f},{pos[1]:6.0f})" if pos else f"{'(no fix)':^15}"
    fuel = st.get("fuel")
    epoch = st.get("epoch", -1)
    return (f"  v{vid}  {st.get('mode', '?'):<14} {str(st.get('committed') or '-'):<10} "
            f"{where}  fuel {'-' if fuel is None else round(fuel, 1)!s:>5}  "
            f"obs {c.get('observations_published', 0):>3}  epoch {'-' if epoch < 0 else epoch:>4}  "
            f"misses {c.get('deadline_misses', 0)}  rounds-timed-out {c.get('rounds_timed_out', 0)}  "
            f"zones {','.join(map(str, st.get('constraints') or [])) or '-'}")


def _gcs(fleet: Fleet, *args: str) -> subprocess.CompletedProcess[str]:
    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    return subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect, *args],
                          capture_output=True, text=True, timeout=30)


def _serve(stack: contextlib.ExitStack, fleet: Fleet, listen: str, keys: Path, out: Path) -> None:
    """Start gcs serve on the fleet and print its URL; the demo flies on without it if it cannot start."""
    from gcs.serve_testing import ServeProcess

    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    try:
        srv = stack.enter_context(ServeProcess(["--listen", listen, "--key", str(keys / "gcs.key"), "--mission",
                                                str(MISSION), "--fleet", fleet.fleet, *connect],
                                               out / "logs" / "gcs-serve.log"))
    except RuntimeError as e:
        print(f"demo: warning: no live map ({str(e).strip()[-200:]})")
        return
    print(f"demo: live map at {srv.url} (gcs serve; its log: {out / 'logs' / 'gcs-serve.log'})")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sitl.fleet.demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, default=75.0, help="wall seconds of flight (default 75)")
    p.add_argument("--speedup", type=float, default=5.0, help="mission seconds per wall second (default 5)")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "demo", help="where the report, map and logs go")
    p.add_argument("--serve-listen", default="127.0.0.1:8080", metavar="HOST:PORT",
                   help="where gcs serve shows the live map (default 127.0.0.1:8080)")
    p.add_argument("--no-serve", action="store_true", help="do not start gcs serve")
    args = p.parse_args(argv)
    out: Path = args.out
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    keys = out / "keys"
    subprocess.run([sys.executable, "-m", "gcs.cli", "keygen", str(keys)], check=True, capture_output=True)
    fleet = Fleet(mission=MISSION, workdir=out, vehicles=[1, 2, 3, 4], speedup=args.speedup,
                  trusted_keys=keys / "gcs.pub")
    print(f"demo: 4 sitl + 4 agentd on 127.0.0.1, mission {MISSION.relative_to(ROOT)}, x{args.speedup:g} speed, "
          f"{args.duration:.0f} s; logs in {out / 'logs'}; every vehicle signs what it publishes with its own key "
          f"({fleet.mission.name} lists them; keys in {out / 'identity'})")
    injected = False
    with fleet, contextlib.ExitStack() as stack:
        if not args.no_serve:
            _serve(stack, fleet, args.serve_listen, keys, out)
        started = time.monotonic()
        while (elapsed := time.monotonic() - started) < args.duration:
            time.sleep(3.0)
            try:
                st = asyncio.run(query_status(fleet, timeout=1.0))
            except Exception as e:  # noqa: BLE001 - status is best effort while processes start
                print(f"  (status unavailable: {e})")
                continue
            print(f"t={fleet.mission_time():6.0f} s mission, {elapsed:4.0f} s wall, {len(st)}/4 vehicles answering")
            for vid in sorted(st):
                print(_line(vid, st[vid]))
            if not injected and elapsed > args.duration / 2:
                injected = True
                r = _gcs(fleet, "nfz", "add", "--id", "demo-zone", "--polygon", NFZ, "--key", str(keys / "gcs.key"))
                print(f"operator: gcs nfz add demo-zone [{NFZ}] -> exit {r.returncode} {r.stdout.strip()} {r.stderr.strip()}")
        final = {}
        try:
            final = asyncio.run(query_status(fleet, timeout=1.0))
        except Exception:  # noqa: BLE001
            pass
    print("demo: every process stopped")
    report = subprocess.run(
        [sys.executable, "-m", "gcs.cli", "report", "--mission", str(MISSION), "--out", str(out),
         *(["--add-nfz", "demo-zone", NFZ] if injected else []),
         *[a for v in fleet.vehicles for a in ("--state-dir", str(fleet.state_dir(v)))]],
        capture_output=True, text=True, timeout=120)
    print(report.stdout.strip())
    if report.returncode != 0:
        print(report.stderr.strip(), file=sys.stderr)
        return 1
    misses = sum(s.get("counters", {}).get("deadline_misses", 0) for s in final.values())
    print(f"demo: deadline misses {misses}; report {out / 'report.md'}, map {out / 'map.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
