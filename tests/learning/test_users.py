import numpy as np
import pytest

from prefnav.learning.users import SoftmaxUser


def test_answer_frequencies_follow_eq7():
    user = SoftmaxUser(np.array([1.0, 0.0]), beta=2.0)
    x = np.array([0.5, 3.0])
    rng = np.random.default_rng(0)
    answers = np.array([user.answer(x, rng) for _ in range(4000)])
    p = 1 / (1 + np.exp(-2.0 * 0.5))
    assert np.mean(answers == 1) == pytest.approx(p, abs=0.03)


def test_weak_user_says_same_for_equal_pairs():
    user = SoftmaxUser(np.array([1.0, 0.0]), delta=1.0)
    probs = user.probabilities(np.zeros(2))
    assert probs[2] == probs.max() and probs.sum() == pytest.approx(1.0)


def test_answers_are_drawn_from_the_generator():
    """The answers are a function of the generator's seed, not of the user alone: the same seed repeats a sequence
    of answers, another seed gives another, and both sides are answered for a nearly indifferent pair."""
    user = SoftmaxUser(np.ones(3))
    x = np.array([0.1, -0.2, 0.05])  # w·x = −0.05/√3: P(+1) ≈ 0.49

    def answers(seed):
        rng = np.random.default_rng(seed)
        return [user.answer(x, rng) for _ in range(40)]

    assert answers(5) == answers(5)
    assert answers(5) != answers(6)
    assert set(answers(5)) == {1, -1}  # strict user: never "about the same"


def test_bad_weights():
    with pytest.raises(ValueError):
        SoftmaxUser(np.zeros(3))
    with pytest.raises(ValueError):
        SoftmaxUser(np.array([np.nan, 1.0]))


def test_a_lapsing_user_flips_a_coin_that_often():
    x = np.array([5.0, 0.0])  # a clear pair: P(+1) = σ(20) without lapses
    user = SoftmaxUser(np.array([1.0, 0.0]), beta=4.0, lapse=0.2)
    np.testing.assert_allclose(user.probabilities(x), [0.9, 0.1, 0.0], atol=1e-8)
    weak = SoftmaxUser(np.array([1.0, 0.0]), beta=4.0, delta=0.5, lapse=0.3)
    assert weak.probabilities(x)[1] == pytest.approx(0.1, abs=1e-6) and weak.probabilities(x).sum() == pytest.approx(1)
    rng = np.random.default_rng(0)
    assert np.mean([user.answer(x, rng) == -1 for _ in range(4000)]) == pytest.approx(0.1, abs=0.015)
    with pytest.raises(ValueError, match="lapse"):
        SoftmaxUser(np.ones(2), lapse=1.5)
    plain = SoftmaxUser(np.array([1.0, 0.0]), beta=4.0)  # lapse 0: the answers as before
    zero = SoftmaxUser(np.array([1.0, 0.0]), beta=4.0, lapse=0.0)
    assert [plain.answer(x * 0.1, np.random.default_rng(s)) for s in range(20)] == [
        zero.answer(x * 0.1, np.random.default_rng(s)) for s in range(20)]
