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


def test_seeded():
    user = SoftmaxUser(np.ones(3))
    x = np.array([0.1, -0.2, 0.05])
    a = [user.answer(x, np.random.default_rng(5)) for _ in range(3)]
    assert len(set(a)) == 1


def test_bad_weights():
    with pytest.raises(ValueError):
        SoftmaxUser(np.zeros(3))
    with pytest.raises(ValueError):
        SoftmaxUser(np.array([np.nan, 1.0]))
