"""The agent's loops outlive a bug in one iteration: logged, counted, restarted; cancellation still stops them."""

from __future__ import annotations

import asyncio
import logging
from types import SimpleNamespace

import pytest

from agentd.daemon import agent as agent_module
from agentd.daemon.agent import Agent


def test_a_crashing_loop_is_restarted_and_counted(monkeypatch, caplog) -> None:
    monkeypatch.setattr(agent_module, "LOOP_RESTART_S", 0.0)
    runs = []

    async def _state_loop() -> None:
        runs.append(1)
        if len(runs) < 3:
            raise KeyError("a bug")

    stub = SimpleNamespace(counters={"loop_restarts": 0})
    with caplog.at_level(logging.ERROR):
        asyncio.run(Agent._supervised(stub, _state_loop))  # type: ignore[arg-type]
    assert len(runs) == 3 and stub.counters["loop_restarts"] == 2
    assert caplog.text.count("agent.loop_crashed loop=state_loop") == 2 and "KeyError" in caplog.text


def test_cancelling_a_supervised_loop_stops_it() -> None:
    async def _epoch_loop() -> None:
        await asyncio.sleep(3600)

    async def go() -> None:
        task = asyncio.create_task(Agent._supervised(SimpleNamespace(counters={"loop_restarts": 0}), _epoch_loop))  # type: ignore[arg-type]
        await asyncio.sleep(0.01)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    asyncio.run(go())


# --- the epoch trace (NegotiationDriver.trace, status ``epoch_trace``) ---

class _OneExchange:
    """A negotiator stub: one Send, then Done once the peers' proposals are in (what patrol does, minus the plan)."""

    kind, vehicle, exchanges, round = "stub", 1, 1, 1

    def begin(self, *, epoch, **_):  # type: ignore[no-untyped-def]
        from agentd.negotiation.base import Proposal, Send
        from agentd.planning.itinerary import Itinerary

        return Send(Proposal(vehicle=1, epoch=epoch, round=1, itinerary=Itinerary(vehicle=1)))

    def on_proposals(self, got, *, alive):  # type: ignore[no-untyped-def]
        from agentd.negotiation.base import Done, Outcome
        from agentd.planning.itinerary import Itinerary

        return Done(Outcome(itinerary=Itinerary(vehicle=1), complete={p.vehicle for p in got} >= alive, replans=0,
                            collisions=0))


def test_the_driver_records_each_epochs_phases_without_changing_the_outcome() -> None:
    import time

    from agentd.daemon.negotiation import TRACE_FIELDS, Inbox, NegotiationDriver
    from agentd.negotiation.base import Proposal
    from agentd.planning.itinerary import Itinerary, VehicleSituation

    async def go() -> tuple[list, dict]:
        inbox = Inbox()
        loop = asyncio.get_running_loop()

        async def publish(p: Proposal) -> None:  # peer 2 had published 3 ms before us; peer 3 publishes 2 ms after
            now = time.monotonic()
            inbox.put(Proposal(vehicle=2, epoch=p.epoch, round=1, itinerary=Itinerary(vehicle=2)),
                      sent=now - 0.003, received=now - 0.002, handed=now - 0.001)

            def late() -> None:
                t = time.monotonic()
                inbox.put(Proposal(vehicle=3, epoch=p.epoch, round=1, itinerary=Itinerary(vehicle=3)),
                          sent=t - 0.001, received=t - 0.0005, handed=t - 0.0002)

            loop.call_later(0.02, late)

        driver = NegotiationDriver(1, _OneExchange(), inbox, publish, round_timeout=1.0, plan_cut=0.1)  # type: ignore[arg-type]
        outcome = await driver.negotiate(
            epoch=7, now=0, situation=VehicleSituation(vehicle=1, position=(0.0, 0.0), fuel=1.0), previous=None,
            last_obs=[], alive=frozenset({2, 3}), problem=None, goal=None, library=None,  # type: ignore[arg-type]
            deadline=loop.time() + 1.0, valid=lambda it: True, scheduled_at=time.monotonic() - 0.004)
        assert outcome.complete
        return list(driver.trace.rows), driver.trace.snapshot()

    rows, snap = asyncio.run(go())
    assert len(rows) == 1 and snap["fields"] == list(TRACE_FIELDS)
    row = dict(zip(TRACE_FIELDS, rows[0]))
    assert row["epoch"] == 7 and row["peers"] == 2 and row["heard"] == 2
    assert row["tick_lag_ms"] >= 4.0
    assert 15.0 <= row["skew_ms"] <= 40.0  # peer 3 published ~20 ms after us
    assert abs(row["last_flight_ms"] - 0.5) < 0.01 and abs(row["handoff_ms"] - 0.3) < 0.01
    assert 0.2 <= row["handler_ms"] < 5.0 and row["handoff_max_ms"] >= 0.99
    assert row["wait_ms"] >= row["skew_ms"] and row["wake_ms"] >= 0 and row["decide_ms"] >= 0
    # the headline subtracts the wait for peer 3's late publication, and nothing else
    assert abs(row["epoch_ms"] - row["skew_ms"] - row["exchange_ms"]) < 1e-6 and 0 < row["exchange_ms"] < row["epoch_ms"]
    assert row["epoch_ms"] == pytest.approx(row["begin_ms"] + row["publish_ms"] + row["wait_ms"] + row["decide_ms"], abs=0.5)
