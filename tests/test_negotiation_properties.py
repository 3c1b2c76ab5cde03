"""Property tests of the negotiation under a hostile network (hypothesis).

Whatever the link does to proposals (drop, delay by an exchange, reorder):
no target is ever committed by two vehicles at once, every epoch takes exactly
N_neg + 1 exchanges, and the same seed reproduces the same run.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agentd.model.problem import FreeSpace, Problem
from sitl.batch import DsaStrategy, LinkModel, simulate
from sitl.batch.scenarios import paper_mission

links = st.builds(
    LinkModel,
    drop=st.sampled_from([0.0, 0.1, 0.3, 0.6, 1.0]),
    delay=st.sampled_from([0.0, 0.2, 0.5]),
    reorder=st.booleans(),
)


class Watch(DsaStrategy):
    """DsaStrategy that records, after every epoch, which targets are committed by whom."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.double_commitments: list[tuple[int, int]] = []

    def decide(self, now, situations, previous, last_obs):
        out = super().decide(now, situations, previous, last_obs)
        heads = [it.committed_target for it in out.values() if it.committed_target is not None]
        if len(heads) != len(set(heads)):
            self.double_commitments.append((now, len(heads) - len(set(heads))))
        return out


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), link=links, p=st.sampled_from([0.0, 0.3, 1.0]), n_neg=st.integers(1, 4))
def test_no_double_commitment_and_bounded_rounds(seed: int, link: LinkModel, p: float, n_neg: int) -> None:
    problem = Problem(paper_mission(seed % 50, n_targets=8, n_vehicles=3), FreeSpace())
    strategy = Watch(problem, seed, link=link, p=p, n_neg=n_neg, max_expansions=12)
    simulate(problem, strategy, 60)
    assert strategy.double_commitments == []
    assert strategy.exchanges and set(strategy.exchanges) == {n_neg + 1}


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), link=links)
def test_same_seed_same_run(seed: int, link: LinkModel) -> None:
    problem = Problem(paper_mission(seed % 50, n_targets=8, n_vehicles=3), FreeSpace())
    a = simulate(problem, DsaStrategy(problem, seed, link=link, max_expansions=12), 50)
    b = simulate(problem, DsaStrategy(problem, seed, link=link, max_expansions=12), 50)
    assert a.log == b.log
    assert (a.trajectories == b.trajectories).all()


def test_a_perfect_link_visits_every_target() -> None:
    problem = Problem(paper_mission(3), FreeSpace())
    result = simulate(problem, DsaStrategy(problem, 3), 200)
    assert {k for _, _, k in result.log} == set(range(problem.n))
