"""What each ``gcs`` command does, once its options are parsed (see gcs.commands for the CLI).

Every network command first builds and checks everything it will send (mission,
key, zone), so bad input fails before a session is opened and changes nothing;
then it opens one session, waits for the vehicles it needs (bounded by
``--timeout``), acts, and closes the session. Return values are exit codes:
0 done, 1 the fleet did not do it (see docs/GCS.md). Output goes to ``out``.
"""

from __future__ import annotations

import asyncio
import json
import sys
import textwrap
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from agentd.errors import MissionError
from agentd.model.mission import Mission
from agentd.model.template import load_mission, parse_no_fly_zone, parse_threat, vehicle_key_text
from agentd.security import (SigningKey, Verifier, generate_keypair, key_id, load_signing_key, load_verify_keys,
                             mission_keys, public_raw, sign_message)
from gcs import messages
from gcs.config import GcsConfig
from gcs.errors import GcsFailure, UsageError
from gcs.link import Link, Opener, newer_revision, open_zenoh
from gcs.logs import merge, read_observations
from gcs.report import build_report, choose_window, with_added_zones, write_report
from gcs.status import headline, render_table

POLL_S = 0.25  # between status polls while waiting for an upload to be taken up
QUERY_S = 1.0  # longest single status query while polling
BINDING_QUERY_S = 2.0  # longest status query for the mission revision a command binds to (replies take ms)
CLEAR = "\x1b[H\x1b[2J"


async def _open(config: GcsConfig, opener: Opener | None) -> Link:
    return Link(await (opener or open_zenoh)(config), config.keys)


def _signed(message: Any, key_path: Path, source: str) -> tuple[bytes, str]:
    return _signed_with(message, load_signing_key(key_path), source)


def _signed_with(message: Any, key: SigningKey, source: str) -> tuple[bytes, str]:
    try:
        return sign_message(message, key), key.id
    except ValueError as e:  # the one way a valid message fails: over the payload limit
        raise MissionError(str(e), source=source) from None


# --- offline commands ---


def _write_keypair(directory: Path, stem: str, force: bool) -> tuple[Path, Path]:
    """``stem``.key and ``stem``.pub in ``directory`` (private, public); GcsFailure names what stopped it."""
    try:
        return generate_keypair(directory, stem, overwrite=force)
    except FileExistsError:
        raise GcsFailure(f"{directory / (stem + '.key')} already exists (use --force to replace it)") from None
    except OSError as e:
        raise GcsFailure(f"cannot write a key pair into {directory}: {e.strerror or e}") from None


def keygen(directory: Path, *, name: str = "gcs", force: bool = False, out: TextIO | None = None) -> int:
    """Write an Ed25519 key pair; print the key id and where the files are."""
    private, public = _write_keypair(directory, name, force)
    print(f"key id {key_id(load_signing_key(private).public)}", file=out)
    print(f"private key {private} (mode 0600: keep it on the GCS)", file=out)
    print(f"public key  {public} (give it to every vehicle: agentd --trusted-keys {public})", file=out)
    return 0


def vehicle_keygen(directory: Path, vehicle: int, *, name: str | None = None, force: bool = False,
                   out: TextIO | None = None) -> int:
    """Write vehicle ``vehicle``'s key pair; print the line its entry in the mission's ``vehicles`` takes."""
    if not 1 <= vehicle <= 255:
        raise UsageError("--vehicle", f"expected a vehicle id 1..255 (its MAVLink system id), got {vehicle}")
    private, public = _write_keypair(directory, name or f"vehicle-{vehicle}", force)
    key = load_signing_key(private)
    print(f"key id {key.id}", file=out)
    print(f"private key {private} (mode 0600: install it on vehicle {vehicle} only: agentd --vehicle-key {private})",
          file=out)
    print(f"public key  {public}", file=out)
    print(f"mission entry: - {{id: {vehicle}, home: [...], key: {vehicle_key_text(public_raw(key.public))}}}", file=out)
    return 0


def summary(m: Mission) -> str:
    """One paragraph describing a validated mission."""
    def plural(n: int, word: str) -> str:
        return f"{n} {word}{'' if n == 1 else 's'}"
    xs, ys = [p[0] for p in m.roi], [p[1] for p in m.roi]
    nfz = ", ".join(z.id for z in m.no_fly_zones)
    threats = ", ".join(f"{t.id} at {t.penalty:g}/m" for t in m.threats)
    text = (
        f"Mission {m.name!r} (revision {m.revision}) is valid: {plural(len(m.targets), 'target')}, "
        f"{plural(len(m.vehicles), 'vehicle')} (ids {', '.join(str(v.id) for v in m.vehicles)}), "
        f"{plural(len(m.no_fly_zones), 'no-fly zone')}{f' ({nfz}; margin {m.nfz_margin_m:g} m)' if nfz else ''}, "
        f"{plural(len(m.threats), 'threat')}{f' ({threats})' if threats else ''}, "
        f"in an ROI of {max(xs) - min(xs):g} × {max(ys) - min(ys):g} m. Planning window t_w {m.t_w:g} s "
        f"({m.steps(m.t_w)} steps of {m.step_s:g} s), epoch {m.epoch_s:g} s, observation {m.t_obs:g} s; "
        f"speed v0 {m.v0:g} m/s at {m.altitude_m:g} m; goal {m.goal.kind.value}; "
        f"DSA p {m.dsa.p:g}, {m.dsa.n_neg} rounds; beta {m.beta:g}."
    )
    return textwrap.fill(text, width=100)


def validate(path: Path, *, out: TextIO | None = None) -> int:
    """Fully validate a mission template (MissionError if it is not valid)."""
    print(summary(load_mission(path)), file=out)
    return 0


# --- upload ---


def _vehicle_line(vid: int, status: Mapping[str, Any] | None, revision: int) -> tuple[bool, str]:
    if status is None:
        return False, f"  vehicle {vid}: no answer"
    theirs = status.get("revision")
    if theirs == revision:
        return True, f"  vehicle {vid}: runs revision {revision}"
    if isinstance(theirs, int) and theirs > revision:
        return False, f"  vehicle {vid}: runs a newer revision {theirs}; this upload was ignored (use --revision)"
    counters = status.get("counters") if isinstance(status.get("counters"), Mapping) else {}
    refused = [f"{r} ×{counters[f'verifier_{r}']}" for r in ("unknown_key", "bad_signature", "replay")
               if isinstance(counters.get(f"verifier_{r}"), int) and counters[f"verifier_{r}"] > 0]
    hint = f" (its verifier refused: {', '.join(refused)})" if refused else ""
    return False, f"  vehicle {vid}: still on revision {theirs}{hint}"


async def upload(config: GcsConfig, mission_path: Path, key_path: Path, revision: int | None, *,
                 opener: Opener | None = None, out: TextIO | None = None, now: float | None = None) -> int:
    """Sign and publish a mission, then poll until its vehicles run it or the timeout passes."""
    mission = load_mission(mission_path)
    now = time.time() if now is None else now
    rev = messages.mission_revision(mission, revision, now)
    payload, kid = _signed(messages.mission_offer(mission, rev, now, config.fleet), key_path, str(mission_path))
    expected = [v.id for v in mission.vehicles]
    started = time.monotonic()
    deadline = started + config.timeout_s
    link = await _open(config, opener)
    try:
        # half the time at most to find the fleet: the rest is for the vehicles to take the mission up
        alive = await link.presence(expected, started + config.timeout_s / 2)
        await link.publish(config.keys.mission(), payload)
        print(f"mission {mission.name!r} revision {rev} signed by key {kid}, published on {config.keys.mission()} "
              f"({len(alive)} vehicles alive)", file=out)
        latest: dict[int, dict[str, Any]] = {}
        while True:
            poll = await link.statuses(max(0.05, min(QUERY_S, deadline - time.monotonic())))
            latest.update(poll.statuses)
            if all(latest.get(v, {}).get("revision") == rev for v in expected) or time.monotonic() >= deadline:
                break
            await asyncio.sleep(min(POLL_S, max(0.0, deadline - time.monotonic())))
    finally:
        await link.close()
    others = sorted(set(latest) - set(expected))
    results = [_vehicle_line(v, latest.get(v), rev) for v in expected + others]
    for _, line in results:
        print(line, file=out)
    took = sum(ok for ok, _ in results)
    print(f"{took} of {len(expected)} vehicles run revision {rev}", file=out)
    if took == 0:
        raise GcsFailure(f"no vehicle took mission revision {rev} within {config.timeout_s:g} s"
                         + ("" if alive else " (no vehicle was seen alive: check --connect / --zenoh-config)"))
    return 0


# --- status and watch ---


class StatusTrust:
    """What ``gcs status`` and ``gcs watch`` check the status replies against (docs/PROTOCOL.md, "Vehicle identity").

    The vehicle keys of a trusted mission: the ``--mission`` file, or the
    newest mission the vehicles serve signed by the operator's ``--key``
    (fetched as ``gcs serve`` does). Without either, or when no vehicle serves
    an authentic one, the replies are shown unchecked and stderr says so once.
    """

    def __init__(self, *, key: Path | None = None, mission: Path | None = None, fleet: str) -> None:
        self.mission = load_mission(mission) if mission is not None else None
        self.verifier = Verifier([_operator_public(key)], fleet=fleet) if key is not None and mission is None else None
        self.warned = False
        self.stale = False  # a vehicle said it flies a newer revision than self.mission: fetch before the next round

    async def fetch(self, link: Link, timeout: float) -> None:
        """Adopt the newest authentic mission the vehicles serve (with ``--key``; a file is kept as given)."""
        if self.verifier is None:
            return
        fetch = await link.mission(self.verifier, timeout)
        for problem in fetch.problems:
            print(f"gcs: warning: {problem}", file=sys.stderr)
        self.mission = fetch.instead_of(self.mission) or self.mission

    def warn_unverified(self) -> None:
        """Say once on stderr that the replies are shown unchecked, when there is no trusted mission.

        Called only when some reply was signed: a fleet without vehicle identity signs nothing, so there is
        nothing the GCS could check and nothing to warn of.
        """
        if self.mission is not None or self.warned:
            return
        self.warned = True
        why = ("no vehicle served a mission signed by --key (a fleet started from mission files serves none: "
               "give --mission FILE)" if self.verifier is not None else
               "give --key (the GCS's key: the signed mission the vehicles serve lists their keys) or --mission FILE")
        print(f"gcs: warning: status replies unverified, anyone on the network could answer as a vehicle: {why}",
              file=sys.stderr)


def _operator_public(path: Path) -> Ed25519PublicKey:
    """The operator's public key from its ``.pub`` or from the private key itself (whichever ``path`` holds)."""
    try:
        return next(iter(load_verify_keys([path]).values()))
    except MissionError:
        pass
    try:
        return load_signing_key(path).public
    except MissionError:
        raise MissionError("expected the GCS's Ed25519 key: its private key (gcs.key) or public key (gcs.pub)",
                           source=str(path)) from None


async def _poll(link: Link, config: GcsConfig, trust: StatusTrust, wait_presence: bool) -> list[dict[str, Any]]:
    """One status round: the mission first when there is none (or the last round saw a newer revision)."""
    if wait_presence:
        await link.presence(None, time.monotonic() + config.timeout_s)
    if trust.mission is None or trust.stale:
        await trust.fetch(link, config.timeout_s)
    poll = await link.statuses(config.timeout_s, mission_keys(trust.mission))
    for problem in poll.problems:
        print(f"gcs: warning: {problem}", file=sys.stderr)
    if poll.statuses and poll.signed:
        trust.warn_unverified()
    trust.stale = trust.mission is not None and newer_revision(trust.mission, poll.statuses)
    return [poll.statuses[v] for v in sorted(poll.statuses)]


async def status(config: GcsConfig, *, as_json: bool = False, key: Path | None = None, mission: Path | None = None,
                 opener: Opener | None = None, out: TextIO | None = None) -> int:
    """Query every vehicle once and print the table (or the raw status dicts as JSON).

    With ``key`` or ``mission``, only replies the vehicle they name signed are
    shown when the mission lists vehicle keys (see :class:`StatusTrust`).
    """
    trust = StatusTrust(key=key, mission=mission, fleet=config.fleet)
    link = await _open(config, opener)
    try:
        statuses = await _poll(link, config, trust, wait_presence=True)
    finally:
        await link.close()
    if as_json:
        print(json.dumps(statuses, indent=2, default=str), file=out)
    else:
        print(headline(statuses, config.fleet), file=out)
        if statuses:
            print(render_table(statuses), file=out)
    if not statuses:
        raise GcsFailure(f"no vehicle of fleet {config.fleet!r} answered within {config.timeout_s:g} s "
                         "(check --connect / --zenoh-config and --fleet)")
    return 0


async def watch(config: GcsConfig, *, interval: float = 1.0, duration: float | None = None, key: Path | None = None,
                mission: Path | None = None, opener: Opener | None = None, out: TextIO | None = None) -> int:
    """Re-query and reprint the status table every ``interval`` s until Ctrl-C or ``duration``."""
    if not interval > 0:
        raise UsageError("--interval", f"expected seconds > 0, got {interval:g}")
    if duration is not None and not duration > 0:
        raise UsageError("--duration", f"expected seconds > 0, got {duration:g}")
    trust = StatusTrust(key=key, mission=mission, fleet=config.fleet)
    out = sys.stdout if out is None else out
    tty = out.isatty()
    end = None if duration is None else time.monotonic() + duration
    link = await _open(config, opener)
    try:
        first = True
        while end is None or time.monotonic() < end:
            started = time.monotonic()
            statuses = await _poll(link, config, trust, wait_presence=first)
            first = False
            stamp = time.strftime("%H:%M:%S")
            text = f"{headline(statuses, config.fleet)} at {stamp}"
            if statuses:
                text += "\n" + render_table(statuses)
            out.write((CLEAR + text + "\n") if tty else (text + "\n\n"))
            out.flush()
            pause = interval - (time.monotonic() - started)
            if end is not None:
                pause = min(pause, end - time.monotonic())
            if pause > 0:
                await asyncio.sleep(pause)
    finally:
        await link.close()
    return 0


# --- commands ---


async def send_command(config: GcsConfig, kind: str, target: messages.VehicleTarget, args: dict[str, Any],
                       key_path: Path, *, opener: Opener | None = None, out: TextIO | None = None,
                       now: float | None = None, mission_revision: messages.MissionBinding = None) -> int:
    """Sign and publish one Command for this fleet; exit 1 if no addressed vehicle was seen alive.

    ``mission_revision``: None binds the command to the fleet's current mission
    revision, asked from the vehicles' status before signing (exit 1, nothing
    sent, when no vehicle says which it flies); ``"any"`` sends it unbound; a
    number binds it to that revision.
    """
    key = load_signing_key(key_path)  # a bad key file, a bad or oversized command fail before any session opens
    _signed_with(messages.command(kind, target, args, time.time() if now is None else now, config.fleet, 0), key,
                 f"{kind} command")
    started = time.monotonic()
    link = await _open(config, opener)
    try:
        alive = await link.presence(None if target == "all" else [target], started + config.timeout_s)
        bound = None if mission_revision == messages.ANY_REVISION else mission_revision
        if mission_revision is None:
            remaining = config.timeout_s - (time.monotonic() - started)  # a vehicle that stalls holds the query
            statuses = (await link.statuses(max(QUERY_S, min(BINDING_QUERY_S, remaining)))).statuses
            bound = messages.current_revision(statuses.values())
            if bound is None:
                raise GcsFailure(
                    f"no vehicle of fleet {config.fleet!r} said which mission revision it flies within "
                    f"{config.timeout_s:g} s, so the {kind} command was not sent: check --connect / --fleet, or give "
                    "--mission-revision REV (or 'any' for whichever each vehicle flies)")
            addressed = statuses if target == "all" else {v: s for v, s in statuses.items() if v == target}
            for vid, status in sorted(addressed.items()):
                theirs = messages.current_revision([status])
                if theirs != bound:
                    print(f"gcs: warning: vehicle {vid} flies mission revision {'none' if theirs is None else theirs}, "
                          f"not {bound}: it will refuse this command until it catches up", file=sys.stderr)
        now = time.time() if now is None else now
        cmd = messages.command(kind, target, args, now, config.fleet, bound)
        payload, kid = _signed_with(cmd, key, f"{kind} command")
        cmd_key = config.keys.cmd(target)
        await link.publish(cmd_key, payload)
    finally:
        await link.close()
    reached = sorted(alive) if target == "all" else sorted(alive & {target})
    binding = "any mission revision" if bound is None else f"mission revision {bound}"
    print(f"{kind} revision {cmd.revision} for {binding} signed by key {kid}, published on {cmd_key}; "
          f"vehicles alive: {', '.join(map(str, reached)) or 'none'}", file=out)
    if not reached:
        who = "no vehicle" if target == "all" else f"vehicle {target}"
        raise GcsFailure(f"{who} was seen alive within {config.timeout_s:g} s: the command may have reached no one")
    return 0


# --- report ---


def report(mission_path: Path, state_dirs: list[Path], out_dir: Path, *, start: float | None = None,
           end: float | None = None, add_nfz: Sequence[tuple[str, str]] = (),
           add_threat: Sequence[tuple[str, str, float]] = (), out: TextIO | None = None) -> int:
    """Merge the state dirs' observation logs and write the section 5.3 report into ``out_dir``."""
    zones = [parse_no_fly_zone(messages.nfz_args(i, poly, option="--add-nfz", source="--add-nfz"), source="--add-nfz")
             for i, poly in add_nfz]
    zones += [parse_threat(messages.threat_args(i, poly, pen, option="--add-threat", source="--add-threat"),
                           source="--add-threat") for i, poly, pen in add_threat]
    mission = with_added_zones(load_mission(mission_path), zones)
    reads = [read_observations(d) for d in state_dirs]
    for r in reads:
        if not r.present:
            print(f"gcs: warning: {r.state_dir} has no observation log (that vehicle observed nothing)", file=sys.stderr)
        if r.corrupt:
            print(f"gcs: warning: {r.state_dir}: {r.corrupt} corrupt log lines skipped", file=sys.stderr)
    merged, duplicates = merge(o for r in reads for o in r.observations)
    window = choose_window(mission, merged, start, end)
    rep = build_report(mission, merged, window, reads, duplicates, frozenset(z.id for z in zones))
    paths = write_report(rep, out_dir)
    m, step = rep.metrics, window.step_s
    t_exp = "never" if m.t_exp == float("inf") else f"{m.t_exp * step:g} s"
    print(f"{mission.name}: mission time {window.start_s:g}-{window.end_s:g} s, {m.observations} observations "
          f"by {len(rep.sequences)} vehicles (merged from {len(reads)} logs: every vehicle also logs its peers')", file=out)
    print(f"t_exp {t_exp}, idle_worst {m.idle_worst * step:g} s, mean ECI {m.eci_mean:.4g}, "
          f"worst ECI {m.eci_worst:.4g}, target utility mean {m.utility_mean:.4f} worst {m.utility_worst:.4f}",
          file=out)
    print("wrote " + ", ".join(str(p) for p in paths), file=out)
    if m.observations == 0:
        raise GcsFailure(f"no observation falls in mission time {window.start_s:g}-{window.end_s:g} s")
    return 0
