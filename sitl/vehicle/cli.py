"""``sitl --id N``: run one kinematic MAVLink vehicle on UDP until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
import time

from agentd.clock import FleetClock
from agentd.errors import MissionError
from agentd.geo import GeoPoint
from sitl.vehicle.flight import FlightConfig
from sitl.vehicle.px4_modes import FlightMode
from sitl.vehicle.udp import run_vehicle
from sitl.vehicle.vehicle import Faults, Vehicle, VehicleConfig

log = logging.getLogger("sitl")

LISTEN_PORT_BASE = 14580  # PX4 SITL: the vehicle's own MAVLink port is 14580 + instance
ONBOARD_PORT_BASE = 14540  # PX4 SITL: the onboard/API link, where agentd --id N listens

DESCRIPTION = """\
A point-mass vehicle that speaks MAVLink 2 over UDP like a PX4 autopilot: it
streams telemetry, accepts missions with the standard mission protocol, obeys
commands and flies at constant cruise speed. It answers every peer that sends it
a datagram, so `mavproxy.py --master=udpout:127.0.0.1:14580+N` works, and it
streams to the onboard port 14540+N where `agentd --id N` listens.
"""

EPILOG = """\
Times given to --fault-* are mission-time seconds on the fleet clock
(speedup x (wall - epoch)). Telemetry rates and mission-protocol timeouts are
wall-clock, whatever the speedup. See docs/SITL.md.
"""


def _triple(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"expected LAT,LON[,ALT], got {text!r}")
    try:
        values = [float(p) for p in parts] + ([0.0] if len(parts) == 2 else [])
        GeoPoint(lat=values[0], lon=values[1], alt=values[2])
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}") from e
    return values[0], values[1], values[2]


def _span(text: str) -> tuple[float, float]:
    start, sep, duration = text.partition(":")
    try:
        if not sep:
            raise ValueError
        s, d = float(start), float(duration)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START_S:DURATION_S, got {text!r}") from None
    if not d > 0:
        raise argparse.ArgumentTypeError(f"the duration in {text!r} must be > 0")
    return s, d


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _port(text: str) -> int:
    if not text.isdigit() or not 0 < int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"expected a UDP port 1..65535, got {text!r}")
    return int(text)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--id", type=int, default=1, help="vehicle id N (1..255); sets the default ports and system id")
    p.add_argument("--sysid", type=int, help="MAVLink system id (default: the vehicle id)")
    p.add_argument("--bind-host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=_port, help="UDP port the vehicle listens on (default 14580+N)")
    p.add_argument("--onboard-host", default="127.0.0.1", help="host of the onboard/API link (default 127.0.0.1)")
    p.add_argument("--onboard-port", type=_port, help="where telemetry is streamed for agentd (default 14540+N)")
    p.add_argument("--no-onboard", action="store_true", help="do not stream to the onboard port")
    p.add_argument("--gcs-port", type=_port, help="also stream to this GCS port (QGC listens on 14550); off by default")
    p.add_argument("--gcs-host", default="127.0.0.1", help="host of the --gcs-port output (default 127.0.0.1)")
    p.add_argument("--home", type=_triple, help="home as LAT,LON[,ALT] (default 40.85,14.27,0, or from --mission)")
    p.add_argument("--mission", metavar="FILE", help="mission template: its origin, this vehicle's home, v0, "
                   "altitude and fuel model become the defaults")
    p.add_argument("--cruise-speed", type=_positive, help="horizontal speed in m/s (default 15, or the mission's v0)")
    p.add_argument("--altitude", type=_positive, help="take-off/RTL altitude above home in m (default 50)")
    p.add_argument("--climb-rate", type=_positive, default=3.0, help="climb and descent rate in m/s (default 3)")
    p.add_argument("--fuel-capacity", type=_positive, help="fuel at start, in fuel units (default 100)")
    p.add_argument("--burn-per-m", type=float, help="fuel burnt per metre flown (default 0: no burn)")
    p.add_argument("--speedup", type=_positive, default=1.0, help="mission seconds per wall second (default 1)")
    p.add_argument("--clock-epoch", type=float, help="UNIX time at which mission time is 0 (default: now)")
    p.add_argument("--mission-capacity", type=int, default=500, help="most mission items accepted (default 500)")
    p.add_argument("--tick-hz", type=_positive, default=20.0, help="integration/send rate in wall Hz (default 20)")
    p.add_argument("--fault-link-drop", type=_span, action="append", default=[], metavar="START_S:DURATION_S",
                   help="neither receive nor send during this span of mission time (repeatable)")
    p.add_argument("--fault-gps-loss", type=float, metavar="START_S", help="lose GPS fix from this mission time on")
    p.add_argument("--fault-battery", type=float, metavar="START_S", help="battery fails at this mission time")
    p.add_argument("--battery-failsafe", choices=("land", "rtl", "none"), default="land",
                   help="what a battery failure in the air makes the vehicle do (default land)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="logging level (default INFO)")
    return p


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> VehicleConfig:
    """The frozen vehicle configuration the flags describe (usage errors exit 2)."""
    if not 1 <= args.id <= 255:
        parser.error(f"--id must be in 1..255, got {args.id}")
    sysid = args.sysid if args.sysid is not None else args.id
    if not 1 <= sysid <= 255:
        parser.error(f"--sysid must be in 1..255, got {sysid}")
    origin, home = GeoPoint(lat=40.85, lon=14.27, alt=0.0), (0.0, 0.0)
    speed, altitude, capacity, burn = 15.0, 50.0, 100.0, 0.0
    if args.mission:
        from agentd.model.template import load_mission

        try:
            mission = load_mission(args.mission)
            home = mission.home(args.id)
        except MissionError as e:
            parser.error(str(e))
        except KeyError:
            parser.error(f"--mission {args.mission}: no vehicle {args.id} in its vehicles list")
        origin = GeoPoint(lat=mission.origin.lat, lon=mission.origin.lon, alt=mission.origin.alt)
        speed, altitude = mission.v0, mission.altitude_of(args.id)  # its own layer, as agentd flies it
        capacity, burn = mission.fuel.capacity, mission.fuel.burn_per_m
    if args.home is not None:
        origin, home = GeoPoint(lat=args.home[0], lon=args.home[1], alt=args.home[2]), (0.0, 0.0)
    if args.burn_per_m is not None and args.burn_per_m < 0:
        parser.error("--burn-per-m must be >= 0")
    failsafe = {"land": FlightMode.LAND, "rtl": FlightMode.RTL, "none": None}[args.battery_failsafe]
    try:
        flight = FlightConfig(home=home, cruise_speed=args.cruise_speed or speed,
                              altitude=args.altitude or altitude, climb_rate=args.climb_rate,
                              fuel_capacity=args.fuel_capacity or capacity,
                              burn_per_m=burn if args.burn_per_m is None else args.burn_per_m)
        faults = Faults(link_drops=tuple(args.fault_link_drop), gps_loss_at=args.fault_gps_loss,
                        battery_failure_at=args.fault_battery)
        return VehicleConfig(system_id=sysid, origin=origin, flight=flight, speedup=args.speedup,
                             mission_capacity=args.mission_capacity, faults=faults, battery_failsafe=failsafe)
    except ValueError as e:
        parser.error(str(e))
    raise AssertionError("unreachable")


async def _serve(vehicle: Vehicle, clock: FleetClock, args: argparse.Namespace) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    port = args.port or LISTEN_PORT_BASE + args.id
    outputs = []
    if not args.no_onboard:
        outputs.append((args.onboard_host, args.onboard_port or ONBOARD_PORT_BASE + args.id))
    if args.gcs_port:
        outputs.append((args.gcs_host, args.gcs_port))
    ready = asyncio.Event()
    task = asyncio.create_task(run_vehicle(vehicle, clock, bind=(args.bind_host, port), outputs=outputs,
                                           tick_hz=args.tick_hz, stop=stop, ready=ready))
    await asyncio.wait([task, asyncio.create_task(ready.wait())], return_when=asyncio.FIRST_COMPLETED)
    if ready.is_set():
        log.info("sitl.ready vehicle=%d sysid=%d listen=%s:%d outputs=%s speedup=%g",
                 args.id, vehicle.config.system_id, args.bind_host, port,
                 ",".join(f"{h}:{p}" for h, p in outputs) or "-", clock.speedup)
    link = await task
    log.info("sitl.stopped vehicle=%d counters=%s", args.id,
             dict(sorted((link.counters + vehicle.counters).items())))


def main(argv: list[str] | None = None) -> int:
    """Run the vehicle; 0 on a clean stop, 1 when the socket cannot be opened, 2 on bad usage."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s %(message)s")
    config = config_from_args(args, parser)
    clock = FleetClock(epoch=args.clock_epoch if args.clock_epoch is not None else time.time(),
                       speedup=args.speedup)
    vehicle = Vehicle(config, now=clock.now())
    try:
        asyncio.run(_serve(vehicle, clock, args))
    except OSError as e:
        log.error("sitl.failed vehicle=%d error=%s", args.id, e)
        return 1
    return 0

