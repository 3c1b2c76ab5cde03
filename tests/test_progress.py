"""Progress within a long run: time-throttled lines and the step-reporting strategy wrapper."""

from __future__ import annotations

import io

import pytest

from agentd.model.problem import FreeSpace, Problem
from sitl import batch
from sitl.batch.progress import Progress, StepProgress
from sitl.batch.scenarios import paper_mission


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_every_s_adds_a_line_whenever_that_long_passed_between_deciles() -> None:
    clock, pipe = FakeClock(), io.StringIO()
    bar = Progress(1000, label="steps", stream=pipe, clock=clock, tty=False, every_s=3.0)
    for step in range(0, 90, 1):  # 9% of the way, one second per step: no decile crossed
        clock.t += 1.0
        bar.update(step)
    lines = pipe.getvalue().splitlines()
    assert len(lines) == 30 and lines[0].startswith("steps [") and "2/1000" in lines[0]
    bar.update(50)  # never backwards
    assert bar.done == 89


def test_every_s_must_be_positive() -> None:
    with pytest.raises(ValueError, match="every_s"):
        Progress(10, every_s=0.0)


def test_step_progress_shows_the_run_and_changes_no_decision() -> None:
    problem = Problem(paper_mission(3), FreeSpace())
    plain = batch.simulate(problem, batch.DsaStrategy(problem, 3), 150)
    clock, pipe = FakeClock(), io.StringIO()
    bar = Progress(150, label="steps", stream=pipe, clock=clock, tty=False)
    wrapped = StepProgress(batch.DsaStrategy(problem, 3), bar)
    shown = batch.simulate(problem, wrapped, 150)
    assert shown.log == plain.log and shown.strategy == "decentralized"
    assert shown.stats == plain.stats  # the wrapped strategy's own counters come through
    assert bar.done > 100 and "steps [" in pipe.getvalue()
