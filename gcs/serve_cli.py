"""The ``gcs serve`` subcommand: its options, checked before anything listens or connects."""

from __future__ import annotations

import argparse
import ipaddress
import math
import secrets
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from agentd.model.template import load_mission
from agentd.security import SigningKey, load_signing_key
from gcs.config import GcsConfig
from gcs.errors import UsageError
from gcs.link import Link, Opener, open_zenoh
from gcs.live import FleetView

DEFAULT_LISTEN = "127.0.0.1:8080"
MIN_TOKEN = 16  # characters: a token an attacker on the LAN cannot guess
MAX_RATE_HZ = 20.0


@dataclass(frozen=True, kw_only=True)
class ServeOptions:
    """How ``gcs serve`` was started (checked by :func:`options_of`)."""

    host: str
    port: int
    token: str | None
    rate_hz: float
    key: SigningKey | None


def add_parser(add: Callable[[str, str], argparse.ArgumentParser]) -> None:
    """Declare ``gcs serve``'s options with the subparser factory of gcs.commands."""
    p = add("serve", "the operator's live map: a web page of the fleet, updated live")
    p.add_argument("--listen", default=DEFAULT_LISTEN, metavar="HOST:PORT",
                   help=f"address to serve on (default {DEFAULT_LISTEN}; a non-loopback one needs a token)")
    p.add_argument("--token", help=f"required on every request (at least {MIN_TOKEN} characters); generated and "
                                   "printed when a non-loopback --listen has none")
    p.add_argument("--key", type=Path, help="the GCS's Ed25519 private key: enables the page's actions and checks "
                                            "the signatures of the mission and zones fetched from the fleet")
    p.add_argument("--mission", type=Path, help="the mission file (default: fetch the signed mission from the fleet)")
    p.add_argument("--rate", type=float, default=4.0, metavar="HZ", help="live frames per second (default 4)")


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6]:PORT`` too) with HOST an IP address or ``localhost``."""
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host:
        raise UsageError("--listen", f"expected HOST:PORT, e.g. {DEFAULT_LISTEN}, got {text!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise UsageError("--listen", f"port must be a number 0..65535, got {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise UsageError("--listen", f"port must be 0..65535, got {port}")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise UsageError("--listen", f"expected an IP address (or localhost) to bind, got {host!r}") from None
    return host, port


def is_loopback(host: str) -> bool:
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def options_of(args: argparse.Namespace, *, err: TextIO | None = None) -> ServeOptions:
    """The checked options; a generated token is announced on ``err``."""
    host, port = parse_listen(args.listen)
    token = args.token
    if token is not None and (len(token) < MIN_TOKEN or not token.isascii() or not token.isprintable()
                              or any(c in token for c in " &#?%")):
        raise UsageError("--token", f"expected at least {MIN_TOKEN} printable ASCII characters without spaces, & # ? %")
    if token is None and not is_loopback(host):
        token = secrets.token_urlsafe(24)
        print(f"gcs serve: {host} is not a loopback address: every request must carry this token: {token}",
              file=err or sys.stderr, flush=True)
    if not (math.isfinite(args.rate) and 0.5 <= args.rate <= MAX_RATE_HZ):
        raise UsageError("--rate", f"expected 0.5..{MAX_RATE_HZ:g} frames per second, got {args.rate:g}")
    key = load_signing_key(args.key) if args.key is not None else None
    if args.mission is None and key is None:
        raise UsageError("--mission", "give the mission file, or --key so the mission can be fetched from the "
                                      "fleet with its signature checked")
    return ServeOptions(host=host, port=port, token=token, rate_hz=args.rate, key=key)


async def serve(config: GcsConfig, args: argparse.Namespace, *, opener: Opener | None = None,
                out: TextIO | None = None) -> int:
    """Check everything, then open the GCS session and serve until stopped."""
    from gcs.serve import run_server  # aiohttp is loaded by this command only

    opts = options_of(args)
    mission = load_mission(args.mission) if args.mission is not None else None
    link = Link(await (opener or open_zenoh)(config), config.keys)
    return await run_server(config, opts, FleetView(mission), link, fetch_mission=mission is None, out=out)
