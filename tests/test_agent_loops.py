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
