"""The query planner: available pairs with skips and repeats, appearances, and a round's seeded draws."""

import numpy as np
import pytest

from prefnav import query_planner as qp
from prefnav.querying import acquisition
from prefnav.querying.acquisition import all_pairs
from prefnav.study_log import Query, Skip
from prefnav.trajectory import synthetic_set


def _as_pairs(mask, pairs):
    return {(int(a), int(b)) for a, b in pairs[mask]}


def test_pair_index_is_the_row_of_all_pairs_in_either_order():
    for n in (2, 5, 9):
        for k, (a, b) in enumerate(all_pairs(n)):
            assert qp.pair_index(int(a), int(b), n) == k == qp.pair_index(int(b), int(a), n)


def test_asked_and_skipped_pairs_are_left_out_until_every_pair_was_asked():
    pairs = all_pairs(4)  # 6 pairs
    asked = {0: Query(0, 1, 0), 1: Query(1, 2, 3), 2: Query(2, 0, 2)}
    skips = [Skip(1, 1)]
    skipped = qp.skipped_pairs(asked, skips)
    assert skipped == {(2, 3)}
    taken = qp.taken_pairs(asked.values(), skipped)
    assert _as_pairs(qp.available_pairs(pairs, 4, taken, skipped), pairs) == {(0, 3), (1, 2), (1, 3)}
    # every pair asked: repeats rather than stall, but never the skipped pair
    everything = {(int(a), int(b)) for a, b in pairs}
    again = qp.available_pairs(pairs, 4, everything, skipped)
    assert _as_pairs(again, pairs) == everything - {(2, 3)}
    # with repeats allowed only the pending queries (and skipped pairs) are excluded
    pending_only = qp.taken_pairs([asked[2]], skipped)
    assert _as_pairs(qp.available_pairs(pairs, 4, pending_only, skipped), pairs) == everything - {(2, 3), (0, 2)}


def test_max_appearances_gives_way_when_too_few_fresh_pairs_remain():
    pairs = all_pairs(5)
    asked = [Query(0, 0, 1), Query(1, 0, 2)]
    shown = qp.appearances(asked, 5)
    assert shown.tolist() == [2, 1, 1, 0, 0]
    available = np.ones(len(pairs), bool)
    fresh = qp.within_appearances(available, pairs, shown, 2, b=3)
    assert _as_pairs(fresh, pairs) == {(1, 2), (1, 3), (1, 4), (2, 3), (2, 4), (3, 4)}  # drive 0 was shown twice
    assert qp.within_appearances(available, pairs, shown, 2, b=7) is available  # 6 fresh pairs < b: the bound gives way


def test_round_size_and_settings():
    assert qp.round_size(4, 10, 8) == 2 and qp.round_size(4, 10, 2) == 4
    for bad in (dict(batch_size=0), dict(max_appearances=-1), dict(batch_method="nope")):
        with pytest.raises(ValueError):
            qp.PlannerSettings(seed=0, **bad)


def test_a_round_draws_the_choice_then_one_flip_per_pair_from_its_seeded_stream():
    ts = synthetic_set(6, 4, np.random.default_rng(0))
    pairs = all_pairs(ts.n)
    cands = acquisition.Candidates(np.random.default_rng(1).normal(size=(50, 4)), ts.phi, pairs,
                                   acquisition.pair_differences(ts.phi, pairs), 1.0, 0.0)
    asked = {0: Query(0, 0, 1), 1: Query(1, 2, 3)}
    settings = qp.PlannerSettings(seed=5, batch_size=3)
    got = qp.new_round(cands, "random", settings, asked, [], [], 3)
    assert [q.id for q in got] == [2, 3, 4]
    assert not {(min(q.a, q.b), max(q.a, q.b)) for q in got} & {(0, 1), (2, 3)}
    # the same draws by hand: default_rng([seed, 7, round_no]), the optimizer first, then the A/B flips
    rng = qp.round_rng(5, 2)
    available = qp.available_pairs(pairs, ts.n, {(0, 1), (2, 3)}, set())
    chosen = acquisition.OPTIMIZERS["random"].choose(cands, 3, available, "greedy", rng)
    expected = qp.shown_in_random_order([(int(pairs[i][0]), int(pairs[i][1])) for i in chosen], rng, 2)
    assert got == expected
    assert qp.new_round(cands, "random", settings, asked, [], [], 3) == got  # the same inputs, the same round
