"""The Broker's choice among library itineraries, goal by goal (section 3.3), and under each ranking."""

from __future__ import annotations

from agentd.model.mission import Goal, GoalConfig, Rank
from agentd.planning.broker import choose
from agentd.planning.itinerary import Itinerary, Visit


def it(name: int, *, utility: float, exposure: float = 0.0, flight_m: float = 100.0, span: int = 10) -> Itinerary:
    return Itinerary(vehicle=1, visits=(Visit(target=name, arrive=span - 1, done=span),), utility=utility,
                     exposure=exposure, flight_m=flight_m, span=span)


LONG = it(0, utility=10.0, exposure=1.0, flight_m=900.0, span=60)  # score 9, rate 9/61
SHORT = it(1, utility=4.0, flight_m=150.0, span=9)  # score 4, rate 0.4
SAFE = it(2, utility=9.5, exposure=0.0, flight_m=950.0, span=62)  # score 9.5, no threat
QUICK = it(3, utility=9.2, exposure=2.0, flight_m=400.0, span=40)  # near-best utility, least flight
LIBRARY = [SHORT, LONG, QUICK, SAFE]


def test_min_eci_takes_the_best_merit_of_the_ranking_in_force() -> None:
    goal = GoalConfig(kind=Goal.MIN_ECI)
    assert choose(LIBRARY, goal) is SAFE  # highest score (window utility less the threat penalty)
    assert choose(LIBRARY, goal, rank=Rank.RATE) is SHORT  # highest score per step
    tie = it(4, utility=9.5, flight_m=500.0, span=62)
    assert choose([SAFE, tie], goal) is tie  # equal merit: the shorter flight


def test_time_and_threat_goals_stay_within_ten_percent_of_the_best_utility() -> None:
    assert choose(LIBRARY, GoalConfig(kind=Goal.MIN_TIME)) is QUICK  # SHORT flies less but is far from the best
    assert choose(LIBRARY, GoalConfig(kind=Goal.MIN_THREAT)) is SAFE


def test_weighted_goal_trades_the_normalized_terms() -> None:
    only_time = GoalConfig(kind=Goal.WEIGHTED, w_eci=0.0, w_time=1.0, w_threat=0.0)
    assert choose(LIBRARY, only_time) is SHORT
    balanced = GoalConfig(kind=Goal.WEIGHTED, w_eci=1.0, w_time=0.5, w_threat=0.5)
    # U/U* - 0.5 F/F* - 0.5 X/X*: QUICK 0.92-0.21-0.5, SAFE 0.95-0.5-0, LONG 1-0.47-0.25, SHORT 0.4-0.08-0
    assert choose(LIBRARY, balanced) is SAFE


def test_nothing_valid_means_no_choice() -> None:
    assert choose([], GoalConfig()) is None
    assert choose(LIBRARY, GoalConfig(), valid=lambda i: False) is None
    assert choose(LIBRARY, GoalConfig(), valid=lambda i: i is not SAFE) is LONG  # the next best score
