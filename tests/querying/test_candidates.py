import numpy as np
import pytest

from prefnav import query_planner
from prefnav.querying import acquisition as acq
from prefnav.querying import candidates as cd

# a small candidate set (few shapes to compile, fast) that still takes over above 300 pairs
SMALL = cd.CandidateConfig(split_directions=6, principal_directions=2, sample_directions=2, extremes=8,
                           neighbour_directions=2, neighbours_per_offset=16, random_pairs=256, exact_below=300,
                           block=256)


def _belief(rng, d=6, m=400, spread=0.4):
    """Samples concentrated around a random direction (a belief after some answers)."""
    mu = rng.standard_normal(d)
    w = mu / np.linalg.norm(mu) + spread * rng.standard_normal((m, d))
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def _valid(pairs, n, b):
    assert pairs.dtype == np.int64 and pairs.shape == (b, 2)
    assert np.all(pairs[:, 0] < pairs[:, 1]) and pairs.min() >= 0 and pairs.max() < n
    assert len({tuple(p) for p in pairs.tolist()}) == b


@pytest.mark.parametrize("optimizer,batch_method", [("mutual_information", "greedy"), ("volume_removal", "medoids"),
                                                    ("thompson", "greedy"), ("random", "greedy"),
                                                    ("information_rate", "greedy")])
def test_small_pools_take_the_exact_path_of_a_study(optimizer, batch_method):
    rng = np.random.default_rng(3)
    n = 20
    phi, w = rng.standard_normal((n, 6)), _belief(rng)
    asked, skipped = {(0, 1), (4, 2), (5, 9)}, {(3, 7)}
    shown = np.bincount([0, 1, 2, 4, 5, 9, 3, 7, 1, 1], minlength=n)

    def cost(p):
        return 1.0 + p.sum(axis=1) / 10.0

    got = cd.choose_pairs(optimizer, w, phi, 1.0, 0.0, 4, np.random.default_rng(7), excluded=asked,
                          skipped=skipped, cost_fn=cost, batch_method=batch_method, shown=shown, max_appearances=3)
    pairs = acq.all_pairs(n)  # what a study's planner does over all pairs
    available = query_planner.available_pairs(pairs, n, {(min(p), max(p)) for p in asked} | skipped, skipped)
    available = query_planner.within_appearances(available, pairs, shown, 3, 4)
    c = acq.Candidates(w, phi, pairs, acq.pair_differences(phi, pairs), 1.0, 0.0,
                       cost(pairs) if optimizer == "information_rate" else None)
    want = pairs[acq.OPTIMIZERS[optimizer].choose(c, 4, available, batch_method, np.random.default_rng(7))]
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("optimizer", acq.OPTIMIZERS.names)
def test_large_pools_never_enumerate_pairs(optimizer, monkeypatch):
    rng = np.random.default_rng(0)
    n = 3000
    phi, w = rng.standard_normal((n, 6)), _belief(rng)
    monkeypatch.setattr(acq, "all_pairs", lambda n: pytest.fail("all_pairs called on a large pool"))
    asked = {tuple(p) for p in cd.random_pairs(n, 50, rng).tolist()}
    got = cd.choose_pairs(optimizer, w, phi, 1.0, 0.0, 3, np.random.default_rng(1), excluded=asked,
                          cost_fn=lambda p: np.full(len(p), 5.0), config=SMALL)
    _valid(got, n, 3)
    assert not {tuple(p) for p in got.tolist()} & {(min(p), max(p)) for p in asked}


def test_candidates_hold_the_best_pair_of_the_pool():
    rng = np.random.default_rng(5)
    n = 400
    phi = rng.standard_normal((n, 6))
    pairs = acq.all_pairs(n)
    x = acq.pair_differences(phi, pairs)
    for spread in (3.0, 0.5, 0.2):  # the prior-like belief, then narrower ones
        w = _belief(rng, m=200, spread=spread)  # 200 samples: both selections score with all of them
        best = acq.scores("mutual_information", w, x, 1.0, 0.0, rng).max()
        got = cd.choose_pairs("mutual_information", w, phi, 1.0, 0.0, 1, np.random.default_rng(2),
                              config=cd.CandidateConfig(exact_below=0))
        mine = acq.scores("mutual_information", w, acq.pair_differences(phi, got), 1.0, 0.0, rng)[0]
        assert mine >= 0.99 * best


def test_candidate_set_is_distinct_ordered_and_bounded():
    rng = np.random.default_rng(1)
    n = 5000
    phi, w = rng.standard_normal((n, 6)), _belief(rng)
    p = cd.candidate_pairs("mutual_information", w, phi, rng)
    assert len(p) <= cd.DEFAULT.capacity(6) and cd.DEFAULT.capacity(6) % cd.DEFAULT.block == 0
    assert np.all(p[:, 0] < p[:, 1]) and len(np.unique(cd.pair_keys(p, n))) == len(p)
    tiny = cd.candidate_pairs("volume_removal", w[:, :2], phi[:5, :2], rng)  # 2k > N: self pairs dropped
    assert len(tiny) <= 10 and np.all(tiny[:, 0] < tiny[:, 1])


def test_the_same_generator_gives_the_same_pairs():
    rng = np.random.default_rng(2)
    phi, w = rng.standard_normal((1000, 6)), _belief(rng)
    a = cd.choose_pairs("expected_cosine", w, phi, 1.0, 0.0, 3, np.random.default_rng(9), config=SMALL)
    b = cd.choose_pairs("expected_cosine", w, phi, 1.0, 0.0, 3, np.random.default_rng(9), config=SMALL)
    np.testing.assert_array_equal(a, b)


def test_appearance_bound_holds_while_it_can_and_then_gives_way():
    rng = np.random.default_rng(4)
    n = 1000
    phi, w = rng.standard_normal((n, 6)), _belief(rng)
    shown = np.zeros(n, int)
    shown[: n // 2] = 5  # half the drives worn out
    got = cd.choose_pairs("mutual_information", w, phi, 1.0, 0.0, 4, np.random.default_rng(0), shown=shown,
                          max_appearances=5, config=SMALL)
    assert np.all(shown[got] < 5)
    got = cd.choose_pairs("thompson", w, phi, 1.0, 0.0, 2, np.random.default_rng(0), shown=shown,
                          max_appearances=5, config=SMALL)
    assert np.all(shown[got] < 5)
    every = np.full(n, 5)
    got = cd.choose_pairs("mutual_information", w, phi, 1.0, 0.0, 2, np.random.default_rng(0), shown=every,
                          max_appearances=5, config=SMALL)
    _valid(got, n, 2)


def test_thompson_falls_back_to_a_free_pair():
    rng = np.random.default_rng(0)
    phi, w = rng.standard_normal((4, 2)), _belief(rng, d=2)
    taken = {(0, 1), (0, 2), (0, 3), (1, 2), (1, 3)}
    got = cd.thompson_pairs(w, phi, 3, rng, taken)
    np.testing.assert_array_equal(got, [[2, 3]])  # the only pair left; no more than there are


def test_every_pair_excluded_allows_repeats_but_not_skips():
    keys = np.arange(5)
    np.testing.assert_array_equal(cd.open_pairs(keys, np.arange(5), np.array([1])), [1, 0, 1, 1, 1])
    np.testing.assert_array_equal(cd.open_pairs(keys, np.array([0, 2]), np.array([2])), [0, 1, 0, 1, 1])


def test_per_sample_person_model_is_scored_on_candidates():
    rng = np.random.default_rng(6)
    phi, w = rng.standard_normal((800, 6)), _belief(rng)
    got = cd.choose_pairs("mutual_information", w, phi, np.full(len(w), 2.0), 0.5, 2, rng,
                          lapse=np.full(len(w), 0.05), config=SMALL)
    _valid(got, 800, 2)


@pytest.mark.parametrize("bad", [dict(extremes=0), dict(random_pairs=0), dict(block=8), dict(split_directions=-1),
                                 dict(neighbour_offsets=(0,))])
def test_config_is_validated(bad):
    with pytest.raises(ValueError):
        cd.CandidateConfig(**bad)


def test_inputs_are_checked():
    w, phi = np.ones((3, 2)) / np.sqrt(2), np.zeros((5, 2))
    with pytest.raises(ValueError, match="unknown optimizer"):
        cd.choose_pairs("oracle", w, phi, 1.0, 0.0, 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="share d"):
        cd.choose_pairs("random", w, np.zeros((5, 3)), 1.0, 0.0, 1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="b must be"):
        cd.choose_pairs("random", w, phi, 1.0, 0.0, 0, np.random.default_rng(0))
