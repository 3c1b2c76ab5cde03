"""The ``gcs`` command line: argparse subcommands, config built once, errors mapped to exit codes.

Exit codes (docs/GCS.md): 0 done; 2 bad operator input (a usage error, a bad
option value, an invalid mission template or zone, a key file that is not one),
which is reported before anything is sent; 1 a failure at run time (no vehicle
answered or took the upload, nothing to report, a file could not be written).
The global options (``--fleet``, ``--zenoh-config``, ``--connect``, ``--timeout``)
may be given before or after the subcommand.
"""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path
from typing import Any, TextIO

from agentd.errors import MissionError
from agentd.transport.base import TransportError
from gcs import messages, operations, serve_cli
from gcs.config import DEFAULT_FLEET, DEFAULT_TIMEOUT_S, GcsConfig
from gcs.errors import GcsError, UsageError, as_gcs_error
from gcs.link import Opener

HELP = """\
Ground station of the fleet planner: state the mission, change it, watch the fleet.

Examples:
  gcs keygen keys/
  gcs keygen keys/ --vehicle 2          (vehicle 2's key pair and its mission key line)
  gcs validate deploy/missions/example.yaml
  gcs upload deploy/missions/example.yaml --key keys/gcs.key --connect tcp/127.0.0.1:7501
  gcs status --key keys/gcs.pub --connect tcp/127.0.0.1:7501
  gcs nfz add --id crane --polygon "100,100 140,100 140,150" --key keys/gcs.key
  gcs nfz remove --id crane --key keys/gcs.key
  gcs rtl --vehicle 2 --key keys/gcs.key
  gcs report --mission deploy/missions/example.yaml --state-dir state/vehicle-1 --out out/report
  gcs serve --key keys/gcs.key --connect tcp/127.0.0.1:7501     # live map on http://127.0.0.1:8080/
See docs/GCS.md for every command.
"""
SIMPLE_COMMANDS = {"rtl": "return to launch", "hold": "hold position", "resume": "resume the mission after hold/rtl"}
_SUB = "_sub"  # suffix of the destinations of global options given after the subcommand


def _global_options(p: argparse.ArgumentParser, *, sub: bool) -> None:
    suffix, default = (_SUB, argparse.SUPPRESS) if sub else ("", None)
    p.add_argument("--fleet", dest="fleet" + suffix, default=default if sub else DEFAULT_FLEET,
                   help=f"fleet name: the key space uav/<fleet>/… (default: {DEFAULT_FLEET})")
    p.add_argument("--zenoh-config", dest="zenoh_config" + suffix, type=Path, default=default,
                   help="Zenoh JSON5 config file (TLS, ACL, endpoints)")
    p.add_argument("--connect", dest="connect" + suffix, action="append", default=default if sub else [],
                   metavar="ENDPOINT", help="Zenoh endpoint of a vehicle, e.g. tcp/127.0.0.1:7501 (repeatable)")
    p.add_argument("--timeout", dest="timeout" + suffix, type=float, default=default if sub else DEFAULT_TIMEOUT_S,
                   metavar="S", help=f"seconds to wait for the fleet (default: {DEFAULT_TIMEOUT_S:g})")


def _key(p: argparse.ArgumentParser) -> None:
    p.add_argument("--key", type=Path, required=True, help="the GCS's Ed25519 private key (from gcs keygen)")


def _vehicle(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default="all", metavar="N|all", help="the vehicle addressed (default: all)")
    p.add_argument("--mission-revision", metavar="REV|any",
                   help="apply only to vehicles flying this mission revision (default: the highest revision the "
                        "vehicles say they fly, asked before signing); 'any': whichever each vehicle flies")


def _trust(p: argparse.ArgumentParser) -> None:
    p.add_argument("--key", type=Path, metavar="FILE",
                   help="the GCS's Ed25519 key (gcs.key, or just gcs.pub): fetch the mission the vehicles serve, "
                        "signed by it, and show only the status replies signed by the vehicle they name when that "
                        "mission lists vehicle keys")
    p.add_argument("--mission", type=Path, metavar="FILE",
                   help="check the status replies against the vehicle keys this mission file lists instead (a fleet "
                        "started from mission files serves none)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcs", description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    _global_options(parser, sub=False)
    common = argparse.ArgumentParser(add_help=False)
    _global_options(common, sub=True)
    cmds = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, help_: str, parent: Any = cmds) -> argparse.ArgumentParser:
        return parent.add_parser(name, help=help_, description=help_, parents=[common])

    p = add("keygen", "write an Ed25519 key pair for signing missions and commands (or a vehicle's messages)")
    p.add_argument("dir", type=Path, help="directory for <name>.key (mode 0600) and <name>.pub")
    p.add_argument("--name", default=None, help="file name stem (default: gcs, or vehicle-N with --vehicle)")
    p.add_argument("--vehicle", type=int, metavar="N",
                   help="a key pair for vehicle N (agentd --vehicle-key); prints the mission's vehicles[].key line")
    p.add_argument("--force", action="store_true", help="replace an existing key pair")

    p = add("validate", "fully validate a mission template and summarise it")
    p.add_argument("mission", type=Path)

    p = add("upload", "sign and publish a mission, then report which vehicles run it")
    p.add_argument("mission", type=Path)
    _key(p)
    p.add_argument("--revision", type=int, help="revision to send (default: max(the file's, now in ms))")

    p = add("status", "query every vehicle's status once and print a table")
    p.add_argument("--json", action="store_true", help="print the vehicles' status dicts as JSON")
    _trust(p)

    p = add("watch", "live status: re-query and reprint until Ctrl-C or --duration")
    p.add_argument("--interval", type=float, default=1.0, metavar="S", help="seconds between queries (default 1)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after this many seconds")
    _trust(p)

    for noun, help_ in (("nfz", "no-fly zones"), ("threat", "threat zones")):
        group = add(noun, help_).add_subparsers(dest="action", required=True, metavar="ACTION")
        p = add("add", f"add a {'no-fly zone' if noun == 'nfz' else 'threat'} on the vehicles", group)
        p.add_argument("--id", required=True, help="zone id (unique in the mission)")
        p.add_argument("--polygon", required=True, metavar='"x,y x,y x,y ..."',
                       help="vertices in metres east,north of the mission origin")
        if noun == "threat":
            p.add_argument("--penalty", type=float, default=1.0, help="cost per metre flown inside (default 1)")
        _vehicle(p)
        _key(p)
        p = add("remove", f"lift a {'no-fly zone' if noun == 'nfz' else 'threat'} added in flight", group)
        p.add_argument("--id", required=True, help="the id it was added with (template zones change with a new upload)")
        _vehicle(p)
        _key(p)

    for name, help_ in SIMPLE_COMMANDS.items():
        p = add(name, help_)
        _vehicle(p)
        _key(p)

    p = add("goal", "switch the fleet's active goal")
    p.add_argument("kind", choices=messages.GOALS)
    for w in ("eci", "time", "threat"):
        p.add_argument(f"--w-{w}", type=float, help=f"weight of {w} (goal weighted only)")
    _vehicle(p)
    _key(p)

    p = add("report", "metrics, tables and maps of a flown mission from the vehicles' state dirs")
    p.add_argument("--mission", type=Path, required=True)
    p.add_argument("--state-dir", type=Path, action="append", required=True, help="a vehicle's state dir (repeatable)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--start", type=float, metavar="S", help="window start, mission seconds (default: before the first observation)")
    p.add_argument("--end", type=float, metavar="S", help="window end, mission seconds (default: the last observation)")
    p.add_argument("--add-nfz", nargs=2, action="append", default=[], metavar=("ID", "POLYGON"),
                   help="a no-fly zone added during the flight, to draw on the map (repeatable)")
    p.add_argument("--add-threat", nargs=3, action="append", default=[], metavar=("ID", "POLYGON", "PENALTY"),
                   help="a threat added during the flight, to draw on the map (repeatable)")

    serve_cli.add_parser(add)
    return parser


def _penalty(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError("--add-threat", f"expected a penalty per metre (a number), got {text!r}") from None


def config_of(args: argparse.Namespace) -> GcsConfig:
    """The frozen config from the global options (after the subcommand wins; endpoints add up)."""
    def pick(name: str) -> Any:
        return getattr(args, name + _SUB, getattr(args, name))
    return GcsConfig(fleet=pick("fleet"), zenoh_config=pick("zenoh_config"),
                     connect=tuple(args.connect) + tuple(getattr(args, "connect" + _SUB, [])),
                     timeout_s=pick("timeout"))


async def execute(args: argparse.Namespace, *, opener: Opener | None = None, out: TextIO | None = None) -> int:
    """Run one parsed command; exceptions are mapped to exit codes by the caller."""
    c = args.command
    if c == "keygen":
        if args.vehicle is not None:
            return operations.vehicle_keygen(args.dir, args.vehicle, name=args.name, force=args.force, out=out)
        return operations.keygen(args.dir, name=args.name or "gcs", force=args.force, out=out)
    if c == "validate":
        return operations.validate(args.mission, out=out)
    if c == "report":
        threats = [(i, poly, _penalty(pen)) for i, poly, pen in args.add_threat]
        return operations.report(args.mission, args.state_dir, args.out, start=args.start, end=args.end,
                                 add_nfz=[tuple(z) for z in args.add_nfz], add_threat=threats, out=out)
    config = config_of(args)
    if c == "upload":
        return await operations.upload(config, args.mission, args.key, args.revision, opener=opener, out=out)
    if c == "status":
        return await operations.status(config, as_json=args.json, key=args.key, mission=args.mission, opener=opener,
                                       out=out)
    if c == "watch":
        return await operations.watch(config, interval=args.interval, duration=args.duration, key=args.key,
                                      mission=args.mission, opener=opener, out=out)
    if c == "serve":
        return await serve_cli.serve(config, args, opener=opener, out=out)
    target = messages.parse_vehicle(args.vehicle)
    if c in ("nfz", "threat") and args.action == "remove":
        kind, cmd_args = f"{c}_remove", messages.zone_id_args(args.id, source=f"{c} remove")
    elif c == "nfz":
        kind, cmd_args = "nfz_add", messages.nfz_args(args.id, args.polygon)
    elif c == "threat":
        kind, cmd_args = "threat_add", messages.threat_args(args.id, args.polygon, args.penalty)
    elif c == "goal":
        kind, cmd_args = "goal", messages.goal_args(args.kind, w_eci=args.w_eci, w_time=args.w_time,
                                                   w_threat=args.w_threat)
    else:
        kind, cmd_args = c, {}
    return await operations.send_command(config, kind, target, cmd_args, args.key, opener=opener, out=out,
                                         mission_revision=messages.parse_mission_revision(args.mission_revision))


def _parse(argv: list[str]) -> argparse.Namespace | int:
    try:
        return build_parser().parse_args(argv)
    except SystemExit as e:  # argparse: --help (0) or a usage error (2)
        return e.code if isinstance(e.code, int) else 2


async def run(argv: list[str], *, opener: Opener | None = None, out: TextIO | None = None) -> int:
    """Parse and run ``argv`` on the running loop (tests pass an in-memory ``opener``)."""
    args = _parse(argv)
    return args if isinstance(args, int) else await _guarded(args, opener=opener, out=out)


def main(argv: list[str]) -> int:
    """The ``gcs`` entry point (called by gcs.cli)."""
    args = _parse(argv)
    if isinstance(args, int):
        return args
    try:
        return asyncio.run(_guarded(args))
    except KeyboardInterrupt:  # Ctrl-C ends a watch normally; anything else was interrupted
        return 0 if args.command in ("watch", "serve") else 130


async def _guarded(args: argparse.Namespace, *, opener: Opener | None = None, out: TextIO | None = None) -> int:
    try:
        return await execute(args, opener=opener, out=out)
    except (GcsError, MissionError, TransportError) as e:
        return as_gcs_error(e).show(args.command)
