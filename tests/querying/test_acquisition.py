import ast

import numpy as np
import pytest

from prefnav.querying import acquisition as acq
from prefnav.querying import batch


@pytest.fixture
def problem():
    rng = np.random.default_rng(0)
    phi = rng.standard_normal((20, 6))
    pairs = acq.all_pairs(20)
    w = rng.standard_normal((300, 6))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    return phi, pairs, acq.pair_differences(phi, pairs), w


def test_all_pairs():
    p = acq.all_pairs(5)
    assert len(p) == 10 and np.all(p[:, 0] < p[:, 1])


@pytest.mark.parametrize("beta", [0.5, 1.0, 3.0])
def test_mi_matches_slow_eq3_loop(problem, beta):
    _, _, x, w = problem
    fast = acq.scores("mutual_information", w, x, beta, 0.0, np.random.default_rng(0))
    slow = acq.mutual_information_reference(w, x.astype(np.float64), beta)
    np.testing.assert_allclose(fast, slow, atol=2e-5)
    assert np.all(fast >= -1e-6) and np.all(fast <= 1.0 + 1e-6)  # bits, binary answer


def test_mi_zero_when_belief_is_certain(problem):
    _, _, x, _ = problem
    w = np.tile([[1.0, 0, 0, 0, 0, 0]], (50, 1))
    mi = acq.scores("mutual_information", w, x, 1.0, 0.0, np.random.default_rng(0))
    np.testing.assert_allclose(mi, 0.0, atol=1e-5)


def test_mi_prefers_easy_informative_pairs():
    # two hypotheses w = ±e0: a pair that differs only along e0 splits them; one along e1 does not
    w = np.array([[1.0, 0.0]] * 50 + [[-1.0, 0.0]] * 50)
    x = np.array([[3.0, 0.0], [0.0, 3.0], [0.1, 0.0]])
    mi = acq.scores("mutual_information", w, x, 1.0, 0.0, np.random.default_rng(0))
    assert np.argmax(mi) == 0 and mi[1] < 1e-6 and mi[2] < mi[0]


@pytest.mark.parametrize("beta", [0.5, 2.0])
def test_sign_information_matches_its_definition(problem, beta):
    _, _, x, w = problem
    x = x[::4]  # the reference loops over queries and sign groups
    fast = acq.scores("sign_information", w, x, beta, 0.0, np.random.default_rng(0))
    slow = acq.sign_information_reference(w, x.astype(np.float64), beta)
    np.testing.assert_allclose(fast, slow, atol=2e-5)
    mi = acq.scores("mutual_information", w, x, beta, 0.0, np.random.default_rng(0))
    assert np.all(fast >= -1e-6) and np.all(fast <= mi + 1e-5)  # the signs are a function of w


def test_sign_information_ignores_what_the_signs_already_say():
    # every sample has the same signs: an answer about magnitudes carries MI but nothing about the signs
    w = np.array([[1.0, 0.2], [0.5, 0.9], [0.8, 0.6], [0.3, 0.95]] * 25)
    x = np.array([[3.0, -3.0], [3.0, 0.0]])
    assert acq.scores("mutual_information", w, x, 1.0, 0.0, np.random.default_rng(0))[0] > 0.05
    np.testing.assert_allclose(acq.scores("sign_information", w, x, 1.0, 0.0, np.random.default_rng(0)), 0.0,
                               atol=1e-6)
    # with both signs of e0 in the belief, the pair along e0 tells them apart
    w2 = np.array([[1.0, 0.1]] * 50 + [[-1.0, 0.1]] * 50)
    s2 = acq.scores("sign_information", w2, np.array([[3.0, 0.0], [0.0, 3.0]]), 1.0, 0.0, np.random.default_rng(0))
    assert s2[0] > 0.3 and s2[1] < 1e-6


def test_sign_information_weak_answers_and_rate(problem):
    _, _, x, w = problem
    weak = acq.scores("sign_information", w, x, 1.0, 0.5, np.random.default_rng(0))
    mi = acq.scores("mutual_information", w, x, 1.0, 0.5, np.random.default_rng(0))
    assert np.all(weak >= -1e-6) and np.all(weak <= mi + 1e-5)
    cost = np.linspace(1.0, 4.0, len(x))
    rate = acq.scores("sign_information_rate", w, x, 1.0, 0.5, np.random.default_rng(0), cost)
    np.testing.assert_allclose(rate, weak / cost, rtol=1e-6)


def test_volume_removal_sign_prefers_even_splits():
    w = np.array([[1.0, 0.0]] * 50 + [[-1.0, 0.0]] * 50)
    x = np.array([[3.0, 0.0], [0.0, 3.0]])
    vr = acq.scores("volume_removal", w, x, 1.0, 0.0, np.random.default_rng(0))
    # both have p̄ = 1/2 here, so equal; now a belief where pair 1 is predictable
    w2 = np.array([[1.0, 1.0]] * 100) / np.sqrt(2)
    vr2 = acq.scores("volume_removal", w2, x, 1.0, 0.0, np.random.default_rng(0))
    assert vr[0] == pytest.approx(vr[1])
    x3 = np.array([[0.0, 0.0], [5.0, 5.0]])  # a tie (maximally uncertain) vs a sure answer
    vr3 = acq.scores("volume_removal", w2, x3, 1.0, 0.0, np.random.default_rng(0))
    assert vr3[0] > vr3[1] and np.all(vr2 <= -0.5 + 1e-6)


def test_weak_mi_three_outcomes(problem):
    _, _, x, w = problem
    mi = acq.scores("mutual_information", w, x, 1.0, 0.5, np.random.default_rng(0))
    assert np.all(np.isfinite(mi)) and np.all(mi >= -1e-6) and mi.max() <= np.log2(3) + 1e-6


def test_expected_cosine_matches_bayes_update_loop(problem):
    _, _, x, w = problem
    fast = acq.scores("expected_cosine", w, x[:40], 1.0, 0.0, np.random.default_rng(0))
    for q in range(40):
        p = 1 / (1 + np.exp(-(w @ x[q])))
        want = 0.0
        for lik in (p, 1 - p):  # P(answer) · ‖E[w | answer]‖ by an explicit reweighting
            post = lik / lik.sum()
            want += lik.mean() * np.linalg.norm(post @ w)
        assert fast[q] == pytest.approx(want, abs=1e-5)
    # a certain belief gains nothing from any question: the expected cosine stays 1
    w1 = np.tile([[0.6, 0.8, 0, 0, 0, 0]], (30, 1))
    np.testing.assert_allclose(acq.scores("expected_cosine", w1, x, 1.0, 0.0, np.random.default_rng(0)), 1.0,
                               atol=1e-5)


def test_thompson_excludes(problem):
    phi, _, _, w = problem
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(5):
        pair = acq.thompson_pair(w, phi, rng, seen)
        assert pair not in seen and pair[0] < pair[1]
        seen.add(pair)


def test_unknown_optimizer(problem):
    with pytest.raises(ValueError, match="unknown optimizer"):
        acq.scores("bald", problem[3], problem[2], 1.0, 0.0, np.random.default_rng(0))


def test_batch_greedy_and_medoids(problem):
    _, _, x, w = problem
    s = acq.scores("mutual_information", w, x, 1.0, 0.0, np.random.default_rng(0))
    avail = np.ones(len(s), bool)
    avail[np.argmax(s)] = False
    g = batch.select("greedy", s, x, 5, avail, np.random.default_rng(0))
    assert len(set(g)) == 5 and np.argmax(s) not in g
    assert np.all(s[g] >= np.sort(s[avail])[-5])
    m = batch.select("medoids", s, x, 5, avail, np.random.default_rng(0))
    assert len(set(m)) == 5 and avail[m].all()

    def spread(idx):
        u = x[idx] / np.linalg.norm(x[idx], axis=1, keepdims=True)
        c = np.abs(u @ u.T)
        return c[np.triu_indices(len(idx), 1)].mean()

    assert spread(m) <= spread(g) + 1e-9  # medoids are at least as diverse as the top 5


def _candidates(problem, cost=None):
    phi, pairs, x, w = problem
    return acq.Candidates(w, phi, pairs, x, 1.0, 0.0, cost)


@pytest.mark.parametrize("name", list(acq.OPTIMIZERS))
@pytest.mark.parametrize("batch_method", list(batch.BATCH_METHODS))
def test_every_optimizer_chooses_b_distinct_available_pairs(problem, name, batch_method):
    c = _candidates(problem, cost=np.linspace(5.0, 20.0, len(problem[1])))
    available = np.random.default_rng(2).random(len(c.pairs)) < 0.5
    chosen = acq.OPTIMIZERS[name].choose(c, 4, available, batch_method, np.random.default_rng(3))
    assert len(chosen) == 4 == len(set(chosen.tolist())) and available[chosen].all()
    again = acq.OPTIMIZERS[name].choose(c, 4, available, batch_method, np.random.default_rng(3))
    np.testing.assert_array_equal(chosen, again)  # a function of the rng's seed
    few = np.zeros(len(c.pairs), bool)
    few[[3, 17]] = True  # fewer available pairs than asked for: those, and nothing else
    assert sorted(acq.OPTIMIZERS[name].choose(c, 4, few, batch_method, np.random.default_rng(3)).tolist()) == [3, 17]


def test_a_scored_optimizer_chooses_its_best_scores(problem):
    c = _candidates(problem)
    available = np.ones(len(c.pairs), bool)
    chosen = acq.OPTIMIZERS["mutual_information"].choose(c, 3, available, "greedy", np.random.default_rng(0))
    s = acq.scores("mutual_information", c.w, c.x, 1.0, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(chosen, np.argsort(-s)[:3])


def test_thompson_choice_is_the_thompson_pair(problem):
    """The registry's thompson picks exactly the pairs thompson_pair draws, skipping unavailable ones."""
    c = _candidates(problem)
    available = np.ones(len(c.pairs), bool)
    first = acq.thompson_pair(c.w, c.phi, np.random.default_rng(4))
    available[np.flatnonzero((c.pairs == first).all(axis=1))] = False
    chosen = acq.OPTIMIZERS["thompson"].choose(c, 3, available, "greedy", np.random.default_rng(4))
    rng, seen, want = np.random.default_rng(4), {first}, []
    for _ in range(3):
        want.append(acq.thompson_pair(c.w, c.phi, rng, seen))
        seen.add(want[-1])
    assert [tuple(c.pairs[i]) for i in chosen] == want and first not in want


def test_scores_takes_every_name_its_error_lists(problem):
    _, _, x, w = problem
    with pytest.raises(ValueError, match="unknown optimizer") as e:
        acq.scores("bald", w, x, 1.0, 0.0, np.random.default_rng(0))
    listed = ast.literal_eval(str(e.value).split("choose from ", 1)[1])
    assert set(listed) == set(acq.SCORED) == set(acq.OPTIMIZERS) - {"thompson"}
    for name in listed:
        s = acq.scores(name, w, x, 1.0, 0.0, np.random.default_rng(0), cost_s=np.full(len(x), 2.0))
        assert s.shape == (len(x),) and np.all(np.isfinite(s))
    with pytest.raises(ValueError, match="without scoring") as e:
        acq.scores("thompson", w, x, 1.0, 0.0, np.random.default_rng(0))
    assert "'thompson'" not in str(e.value).split("optimizers with scores:")[1]


def test_registry_lookups_name_their_choices(problem):
    _, _, x, _ = problem
    with pytest.raises(ValueError, match=r"unknown batch method 'top'; choose from \('greedy', 'medoids'\)"):
        batch.select("top", np.zeros(len(x)), x, 2, np.ones(len(x), bool), np.random.default_rng(0))
    assert str(acq.OPTIMIZERS) == str(acq.OPTIMIZERS.names) and "thompson" in acq.OPTIMIZERS


def test_learn_offers_exactly_the_registries():
    import argparse

    from prefnav.commands import learn
    from prefnav.learning.belief import BELIEFS

    p = argparse.ArgumentParser()
    learn.add_arguments(p)
    choices = {a.dest: a.choices for a in p._actions}
    assert list(choices["optimizer"]) == list(acq.OPTIMIZERS) and list(choices["belief"]) == list(BELIEFS)
    assert list(choices["batch_method"]) == list(batch.BATCH_METHODS)
    assert all(name in choices["optimizer"] for name in acq.OPTIMIZERS) and "nope" not in choices["belief"]


# ------------------------------------------------------------------- the inferred person model: β and ε per sample


def _person(m, seed=1):
    rng = np.random.default_rng(seed)
    return np.exp(rng.normal(0, 1, m)), rng.beta(1, 19, m)


@pytest.mark.parametrize("name, reference", [("mutual_information", acq.mutual_information_reference),
                                             ("sign_information", acq.sign_information_reference)])
def test_per_sample_beta_and_lapses_match_the_definition(problem, name, reference):
    _, _, x, w = problem
    beta, lapse = _person(len(w))
    fast = acq.scores(name, w, x, beta, 0.0, np.random.default_rng(0), lapse=lapse)
    np.testing.assert_allclose(fast, reference(w, x.astype(np.float64), beta, lapse), atol=3e-5)
    assert not np.allclose(fast, acq.scores(name, w, x, 1.0, 0.0, np.random.default_rng(0)), atol=1e-3)


@pytest.mark.parametrize("name", ["mutual_information", "volume_removal", "expected_cosine", "sign_information"])
@pytest.mark.parametrize("delta", [0.0, 0.5])
def test_per_sample_scores_without_lapses_equal_the_scalar_path(problem, name, delta):
    _, _, x, w = problem
    rng = np.random.default_rng(0)
    scalar = acq.scores(name, w, x, 2.0, delta, rng)
    per_sample = acq.scores(name, w, x, np.full(len(w), 2.0), delta, rng, lapse=np.zeros(len(w)))
    np.testing.assert_allclose(per_sample, scalar, atol=3e-5)


def test_expected_cosine_with_lapses_matches_the_bayes_update_loop(problem):
    _, _, x, w = problem
    beta, lapse = _person(len(w))
    got = acq.scores("expected_cosine", w, x[:20], beta, 0.0, np.random.default_rng(0), lapse=lapse)
    p = lapse[:, None] / 2 + (1 - lapse[:, None]) / (1 + np.exp(-beta[:, None] * (w @ x[:20].T)))
    want = [sum(np.linalg.norm((r[:, q] / len(w)) @ w) for r in (p, 1 - p)) for q in range(20)]
    np.testing.assert_allclose(got, want, atol=2e-5)


def test_candidates_thin_per_sample_arrays_with_the_samples():
    rng = np.random.default_rng(0)
    phi = rng.standard_normal((200, 3))
    pairs = acq.all_pairs(200)
    w = rng.standard_normal((1000, 3))
    beta, lapse = np.arange(1000.0), np.arange(1000.0) / 1000
    c = acq.Candidates(w, phi, pairs, acq.pair_differences(phi, pairs), beta, 0.0, None, lapse)
    ws, bs, es = c.selected()
    idx = acq.selection_index(1000, len(pairs))
    assert idx is not None and len(ws) == len(idx) < 1000
    np.testing.assert_array_equal(ws, w[idx])
    np.testing.assert_array_equal(bs, idx.astype(float))
    np.testing.assert_array_equal(es, idx / 1000)
    np.testing.assert_array_equal(acq.selection_samples(w, len(pairs)), ws)
    small = c._replace(beta=1.5, lapse=None, w=w[:100])
    assert small.selected()[0] is small.w and small.selected()[1:] == (1.5, None)
