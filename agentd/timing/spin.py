"""Run SPIN on the generated model: ``spin -a``, gcc, ``pan``, and ``spin -t`` for the trace.

This is the one module of the package that does I/O (subprocesses in a scratch
directory). Verdicts are cached per model text, so a search followed by a
startup check does not compile the same model twice.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from agentd.timing.errors import TimingError
from agentd.timing.network import PERCEPTOR, IntentionNetwork
from agentd.timing.promela import EVENT_PREFIX, generate

TOOL_TIMEOUT_S = 60.0
_EVENT = re.compile(rf"^\s*{EVENT_PREFIX} (\d+) (\w+) (\w+)(?: (\w+))?\s*$")
_CACHE: dict[str, Verdict] = {}
_CACHE_SIZE = 128


@dataclass(frozen=True, kw_only=True)
class TraceStep:
    """One step of a counterexample: at ``tick`` (``time_s``), ``process`` did ``event``."""

    tick: int
    time_s: float
    process: str  # "Perceptor" or an intention name
    event: str  # "stimulus", "start", an outcome such as "none_safe", "completed", "deadline_missed"
    channel: str | None = None  # the channel handed on, for outcome events
    target: str | None = None  # who receives on that channel


@dataclass(frozen=True, kw_only=True)
class Verdict:
    """What SPIN decided about ``A[] not Perceptor.Error`` for one network."""

    safe: bool
    states: int  # states stored by pan
    transitions: int
    depth: int  # maximum search depth reached
    trace: list[TraceStep] | None  # the counterexample when unsafe
    seconds: float  # wall time of spin -a + gcc + pan (+ trail replay)
    pan_seconds: float  # wall time of the state-space search alone


def tools() -> tuple[str, str]:
    """Paths of spin and gcc, or a TimingError saying how to get them."""
    spin, gcc = shutil.which("spin"), shutil.which("gcc")  # spin -a itself preprocesses with gcc
    if spin is None:
        raise TimingError("the SPIN model checker is not installed: `apt-get install spin` "
                          "(Debian package spin; `make setup` installs it)")
    if gcc is None:
        raise TimingError("no C compiler (gcc) to build SPIN's verifier: `apt-get install gcc`")
    return spin, gcc


def _run(argv: list[str], cwd: Path, what: str) -> str:
    try:
        done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=TOOL_TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        raise TimingError(f"{what} took more than {TOOL_TIMEOUT_S:g} s") from exc
    out = done.stdout + done.stderr
    if done.returncode != 0 and what != "pan":  # pan exits non-zero on a found error
        raise TimingError(f"{what} failed (exit {done.returncode}):\n{out.strip()}")
    return out


def _count(pattern: str, text: str) -> int:
    m = re.search(pattern, text)
    if m is None:
        raise TimingError(f"cannot read {pattern!r} in pan's output:\n{text}")
    return int(m.group(1))


def parse_trace(net: IntentionNetwork, replay: str) -> list[TraceStep]:
    """The ``EV`` lines of ``spin -t`` output as steps."""
    steps = []
    for line in replay.splitlines():
        m = _EVENT.match(line)
        if m is None:
            continue
        tick, process, event, channel = int(m.group(1)), m.group(2), m.group(3), m.group(4)
        target = net.target(channel) if channel else None
        steps.append(TraceStep(tick=tick, time_s=net.seconds(tick), process=process, event=event,
                               channel=channel, target=target))
    return steps


def _search(net: IntentionNetwork, text: str) -> Verdict:
    spin, gcc = tools()
    # About 7 steps per tick and a few per handoff; pan is rerun deeper (no recompile) if short.
    depth_limit = 10 * (net.deadline_ticks + 10) + 40 * (net.max_replans + 2) * len(net.intentions)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="agentd-verify-") as tmp:
        cwd = Path(tmp)
        (cwd / "model.pml").write_text(text)
        _run([spin, "-a", "model.pml"], cwd, "spin -a")
        _run([gcc, "-O0", "-w", "-DSAFETY", "-o", "pan", "pan.c"], cwd, "gcc")
        for _ in range(4):
            pan_started = time.perf_counter()
            out = _run(["./pan", f"-m{depth_limit}", "-w18"], cwd, "pan")
            pan_seconds = time.perf_counter() - pan_started
            if "max search depth too small" not in out:
                break
            depth_limit *= 4
        else:
            raise TimingError(f"pan's search depth {depth_limit} is still too small (our bug):\n{out}")
        errors = _count(r"errors: (\d+)", out)
        trace = None
        if errors:
            if "assertion violated" not in out:
                # A deadlock or invalid end state means the model is wrong, not the network.
                raise TimingError(f"the generated model is broken (our bug), pan says:\n{out}")
            trace = parse_trace(net, _run([spin, "-t", "-T", "model.pml"], cwd, "spin -t"))
            if not trace or trace[-1].event != "deadline_missed":
                raise TimingError(f"the counterexample does not end in a deadline miss (our bug):\n{trace}")
        return Verdict(safe=errors == 0, states=_count(r"(\d+) states, stored", out),
                       transitions=_count(r"(\d+) transitions", out),
                       depth=_count(r"depth reached (\d+)", out), trace=trace,
                       seconds=time.perf_counter() - started, pan_seconds=pan_seconds)


def check(net: IntentionNetwork, *, cache: bool = True) -> Verdict:
    """Model-check ``A[] not Perceptor.Error`` for ``net`` with SPIN."""
    tools()  # even a cached verdict needs the checker present: the same answer with or without cache
    text = generate(net)
    if cache and text in _CACHE:
        return _CACHE[text]
    verdict = _search(net, text)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[text] = verdict
    return verdict


def running_at_miss(trace: list[TraceStep]) -> TraceStep | None:
    """The ``start`` step of the intention still running at the end of the trace, if any."""
    starts = [k for k, step in enumerate(trace) if step.event == "start"]
    if not starts:
        return None
    last = trace[starts[-1]]
    if any(step.process == last.process for step in trace[starts[-1] + 1:]):
        return None  # it handed the token on: the miss came at a handoff, not inside an intention
    return last


def render_trace(net: IntentionNetwork, trace: list[TraceStep]) -> str:
    """The counterexample as a table a person reads: who ran when, where the deadline went."""
    width = max(len(str(net.deadline_s)), 5)
    rows = []
    started: dict[str, int] = {}
    for s in trace:
        who = net.intention(s.process).label if s.process != PERCEPTOR else PERCEPTOR
        if s.event == "stimulus":
            what = "stimulus -> " + net.intention(s.target or "").label
        elif s.event == "start":
            started[s.process] = s.tick
            what = f"starts (budget {net.budget_s(s.process):g} s)"
        elif s.event == "completed":
            what = "reaction completed in time"
        elif s.event == "deadline_missed":
            rule = "a reaction must complete before it" if net.strict else "completing at it is in time"
            what = f"DEADLINE MISSED (deadline {net.deadline_s:g} s, {'strict' if net.strict else 'non-strict'}: {rule})"
        else:
            to = PERCEPTOR if s.target == PERCEPTOR else net.intention(s.target or "").label
            what = f"{s.event} -> {to} ({s.channel})"
            ready = started.get(s.process, s.tick) + net.budget_ticks(s.process)
            if s.tick > ready:  # only possible under the non-urgent reading
                what += f"  [done at t={net.seconds(ready):g} s, handoff delayed {net.seconds(s.tick - ready):g} s]"
        rows.append(f"  t={s.time_s:>{width}g} s  tick {s.tick:>4}  {who:<10} {what}")
    holder = running_at_miss(trace)
    if holder is not None and trace and trace[-1].event == "deadline_missed":
        label = net.intention(holder.process).label
        end = net.seconds(holder.tick + net.budget_ticks(holder.process))
        rows.append(f"  at the miss {label} was still running (started t={holder.time_s:g} s, "
                    f"would end t={end:g} s)")
    return "\n".join(rows)
