"""Several people sharing w (learning.person), each with their own β and lapse rate: NUTS against an importance-sampled
known answer, widening and cutting a warm start when people come and go, the one-person path unchanged, checkpoints."""

import jax
import numpy as np
import pytest

from prefnav.features import unit
from prefnav.learning import belief, person, prior
from prefnav.learning.types import people_of
from prefnav.store import StudyFolder, belief_misfit, read_belief

INFERRED = belief.BeliefConfig(person_model="inferred", n_samples=2000)
SMALL = belief.BeliefConfig(person_model="inferred", n_samples=400)
BETAS = (0.5, 5.0)  # person 0 close to random, person 1 decisive


def _answers(seed: int, n: int, d: int, betas=BETAS):
    """n answers alternating between len(betas) people of these β who share one w (no lapses)."""
    rng = np.random.default_rng(seed)
    w_true = unit(rng.standard_normal(d))
    x = rng.standard_normal((n, d)) * 1.5
    who = np.arange(n) % len(betas)
    p = 1 / (1 + np.exp(-np.asarray(betas)[who] * (x @ w_true)))
    return x, np.where(rng.random(n) < p, 1.0, -1.0), who


def _importance_sampled(x, y, who, n_people, n_proposals, seed):
    """The joint posterior's moments by importance sampling, in numpy: u uniform on the sphere, each person's
    log β ~ Normal(0, 1.5) and ε ~ Beta(1, 19) (INFERRED's priors), weighted by the lapse likelihood of each answer
    with its person's β and ε. Returns {name: (mean, sd)} for w and log β (per person), and the effective number of
    proposals."""
    rng = np.random.default_rng(seed)
    logw, ws, ss = [], [], []
    for _ in range(n_proposals // 250_000):
        u = rng.standard_normal((250_000, x.shape[1]))
        w = u / np.linalg.norm(u, axis=1, keepdims=True)
        s = 1.5 * rng.standard_normal((250_000, n_people))
        eps = rng.beta(1.0, 19.0, (250_000, n_people))
        r = (w @ x.T) * np.exp(s)[:, who] * y  # β_person · y · w·x per answer
        logw.append(np.logaddexp(np.log(eps[:, who] / 2), np.log1p(-eps[:, who]) - np.logaddexp(0.0, -r)).sum(axis=1))
        ws.append(w)
        ss.append(s)
    logw = np.concatenate(logw)
    p = np.exp(logw - logw.max())
    p /= p.sum()
    mom = {}
    for name, v in (("w", np.concatenate(ws)), ("s", np.concatenate(ss))):
        m = p @ v
        mom[name] = (m, np.sqrt(p @ (v - m) ** 2))
    return mom, 1 / np.sum(p**2)


def test_make_data_keeps_who_answered_and_checks_it():
    x, y, who = _answers(0, 10, 3)
    data = belief.make_data(x, y, person=who)
    assert data.n_people == 2 and data.person.dtype == np.int32 and data.person.shape == (64,)
    np.testing.assert_array_equal(data.person[:10], who)
    assert not data.person[10:].any()  # 0 in the padding
    assert belief.make_data(x, y, person=who, n_people=4).n_people == 4  # people who have not answered yet
    assert belief.make_data(x, y, person=np.zeros(10, int), n_people=3).n_people == 3
    with pytest.raises(ValueError, match=">= 0"):
        belief.make_data(x, y, person=who - 1)
    with pytest.raises(ValueError, match="out of range for 2 people"):
        belief.make_data(x, y, person=who * 2, n_people=2)
    with pytest.raises(ValueError, match="one index per answer"):
        belief.make_data(x, y, person=who[:9])
    with pytest.raises(ValueError, match="integer"):
        belief.make_data(x, y, person=who + 0.5)
    with pytest.raises(ValueError, match="n_people"):
        belief.make_data(x, y, n_people=0)


def test_one_persons_data_and_belief_are_as_they_were():
    x, y, _ = _answers(1, 12, 3)
    plain = belief.make_data(x, y)
    assert plain.person is None and plain.n_people == 1
    for alone in (belief.make_data(x, y, person=np.zeros(12, int)), belief.make_data(x, y, n_people=1)):
        assert alone.person is None and alone.n_people == 1
        for a, b in zip(alone, plain, strict=True):
            np.testing.assert_array_equal(a, b)
    st = belief.update(belief.init(3, jax.random.key(0), SMALL), plain, jax.random.key(1), SMALL)
    assert st.betas.shape == st.lapses.shape == (400,) and st.z.shape == (400, 5) and people_of(st) == 1
    again = belief.update(belief.init(3, jax.random.key(0), SMALL, n_people=1),
                          belief.make_data(x, y, person=np.zeros(12, int)), jax.random.key(1), SMALL)
    for a, b in zip(again, st, strict=True):
        np.testing.assert_array_equal(a, b)
    # the fixed model ignores who answered: the same numbers as without people
    fixed = belief.BeliefConfig(n_samples=400)
    with_people = belief.update(belief.init(3, jax.random.key(0), fixed, n_people=2),
                                belief.make_data(x, y, person=np.arange(12) % 2), jax.random.key(1), fixed)
    without = belief.update(belief.init(3, jax.random.key(0), fixed), plain, jax.random.key(1), fixed)
    for a, b in zip(with_people, without, strict=True):
        np.testing.assert_array_equal(a, b)
    assert with_people.betas is None


def test_the_prior_of_several_people():
    st = belief.init(3, jax.random.key(0), belief.BeliefConfig(person_model="inferred", n_samples=20_000), n_people=3)
    one = belief.init(3, jax.random.key(0), belief.BeliefConfig(person_model="inferred", n_samples=20_000))
    assert st.z.shape == (20_000, 9) and st.positions.shape == (16, 9) and st.inv_mass.shape == (9, 9)
    assert st.betas.shape == st.lapses.shape == (20_000, 3) and people_of(st) == 3
    np.testing.assert_array_equal(st.samples, one.samples)  # the directions, and person 0, are one person's
    np.testing.assert_array_equal(st.betas[:, 0], one.betas)
    np.testing.assert_array_equal(st.lapses[:, 0], one.lapses)
    log_beta = np.log(st.betas)
    np.testing.assert_allclose(log_beta.mean(0), 0.0, atol=0.04)
    np.testing.assert_allclose(log_beta.std(0), 1.5, rtol=0.02)
    np.testing.assert_allclose(st.lapses.mean(0), 0.05, atol=0.002)
    assert abs(np.corrcoef(log_beta.T)[0, 1]) < 0.03  # independent people
    w, b, e = person.split(st.z, 3, 3)
    np.testing.assert_array_equal(b, st.betas)
    np.testing.assert_array_equal(e, st.lapses)
    with pytest.raises(ValueError, match="n_people"):
        belief.init(3, jax.random.key(0), INFERRED, n_people=0)


@pytest.fixture(scope="module")
def known_answer():
    """d = 3, 40 answers alternating between a person close to random (β = 0.5) and a decisive one (β = 5), and the
    importance-sampled moments of their joint posterior (1M proposals, about 5 s)."""
    x, y, who = _answers(3, 40, 3)
    mom, n_eff = _importance_sampled(x, y, who, 2, 1_000_000, seed=11)
    return belief.make_data(x, y, person=who), mom, n_eff


def test_nuts_of_two_people_matches_the_importance_sampled_posterior(known_answer):
    """Mean direction and each person's mean log β within 4.5 combined Monte-Carlo standard errors of the known
    answer (NUTS: sd/√ESS with its ESS, the minimum over all coordinates; the reference: sd/√n_eff), sds within 20%,
    and the decisive person's β above the other's."""
    data, mom, n_eff = known_answer
    assert n_eff > 1500
    state = belief.init(data.d, jax.random.key(1), INFERRED, n_people=2)
    state = belief.update(state, data, jax.random.key(2), INFERRED)  # from the prior
    state = belief.update(state, data, jax.random.key(3), INFERRED)  # warm-started, as in a study
    diag = state.diagnostics
    assert diag.divergences <= 0.01 * 2000 and diag.rhat < 1.05 and diag.ess > 200
    assert state.z.shape == (2000, 7) and state.betas.shape == state.lapses.shape == (2000, 2)
    np.testing.assert_allclose(np.linalg.norm(state.samples, axis=1), 1.0, atol=1e-9)
    for name, got in (("w", state.samples), ("s", np.log(state.betas))):
        mean, sd = mom[name]
        se = np.sqrt(sd**2 / diag.ess + sd**2 / n_eff)
        assert np.all(np.abs(got.mean(axis=0) - mean) < 4.5 * se), (name, got.mean(axis=0), mean, se)
        np.testing.assert_allclose(got.std(axis=0), sd, rtol=0.2, err_msg=name)
    log_beta = np.log(state.betas)
    assert log_beta[:, 1].mean() > log_beta[:, 0].mean() + 1.0
    assert np.mean(state.betas[:, 1] > state.betas[:, 0]) > 0.9
    est = person.estimates(state.betas, state.lapses)
    assert len(est) == 2 and est[1].beta_90[0] > est[0].beta
    with pytest.raises(ValueError, match="estimates"):
        person.estimate(state.betas, state.lapses)


def test_the_reference_of_two_people_resamples_their_joint_posterior(known_answer):
    data, mom, _ = known_answer
    cfg = belief.BeliefConfig(method="reference", person_model="inferred", n_samples=2000, ref_proposals=400_000)
    st = belief.update(belief.init(3, jax.random.key(0), cfg, n_people=2), data, jax.random.key(5), cfg)
    assert st.diagnostics.method == "reference" and st.z.shape == (2000, 7) and st.betas.shape == (2000, 2)
    w, b, e = person.split(st.z, 3, 2)
    np.testing.assert_allclose(w, st.samples, atol=1e-6)
    np.testing.assert_allclose(b, st.betas, rtol=1e-9)
    np.testing.assert_allclose(e, st.lapses, rtol=1e-9)
    np.testing.assert_allclose(np.log(st.betas).mean(0), mom["s"][0], atol=0.35)
    np.testing.assert_allclose(st.samples.mean(0), mom["w"][0], atol=0.1)


def test_a_new_participant_widens_the_belief_and_a_leaving_one_cuts_it():
    x, y, who = _answers(4, 24, 3)
    first = who == 0
    alone = belief.update(belief.init(3, jax.random.key(0), SMALL),
                          belief.make_data(x[first], y[first], person=who[first]), jax.random.key(1), SMALL)
    assert alone.betas.shape == (400,)
    # the state widened: u and person 0 kept, person 1 from the prior, deterministic in the key
    wide = prior.resize_people(alone, 3, 2, jax.random.key(9), SMALL)
    assert wide.z.shape == (400, 7) and wide.positions.shape == (16, 7) and wide.betas.shape == (400, 2)
    np.testing.assert_array_equal(wide.z[:, [0, 1, 2, 3, 5]], alone.z)
    np.testing.assert_array_equal(wide.positions[:, [0, 1, 2, 3, 5]], alone.positions)
    np.testing.assert_array_equal(wide.betas[:, 0], alone.betas)
    np.testing.assert_array_equal(wide.z, prior.resize_people(alone, 3, 2, jax.random.key(9), SMALL).z)
    keep = np.ix_([0, 1, 2, 3, 5], [0, 1, 2, 3, 5])
    np.testing.assert_array_equal(wide.inv_mass[keep], alone.inv_mass)
    assert wide.inv_mass[4, 4] == pytest.approx(1.5**2) and wide.inv_mass[6, 6] == pytest.approx(np.pi**2 / 6 + 0.0540,
                                                                                                  abs=1e-3)
    assert not wide.inv_mass[4, [0, 1, 2, 3, 5, 6]].any()
    # and cut back: exactly the one person's state again
    cut = prior.resize_people(wide, 3, 1, jax.random.key(9), SMALL)
    for name in ("samples", "z", "positions", "inv_mass", "betas", "lapses"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(alone, name), err_msg=name)
    # an update with person 1's first answers widens the state itself
    both = belief.update(alone, belief.make_data(x, y, person=who), jax.random.key(2), SMALL)
    assert both.betas.shape == both.lapses.shape == (400, 2) and both.z.shape == (400, 7) and people_of(both) == 2
    assert both.inv_mass.shape == (7, 7) and both.positions.shape == (16, 7)
    diag = both.diagnostics
    assert np.isfinite(diag.ess) and diag.ess > 50 and diag.rhat < 1.1 and diag.divergences <= 8
    # after an undo of person 1's answers (or their exclusion), back to one person
    back = belief.update(both, belief.make_data(x[first], y[first]), jax.random.key(3), SMALL)
    assert back.betas.shape == (400,) and back.z.shape == (400, 5) and back.diagnostics.ess > 50
    # a third person who has not answered yet: their β stays the prior's
    three = belief.update(both, belief.make_data(x, y, person=who, n_people=3), jax.random.key(4), SMALL)
    assert three.betas.shape == (400, 3) and abs(np.log(three.betas[:, 2]).mean()) < 0.5


def test_the_person_positions_are_resized_as_people_come_and_go():
    theta = np.arange(2 * 9, dtype=float).reshape(2, 9)  # d = 3, three people: (u, s1 s2 s3, t1 t2 t3)
    np.testing.assert_array_equal(person.resize(theta, 3, 2), theta[:, [0, 1, 2, 3, 4, 6, 7]])
    new = np.array([[-1.0, -2.0], [-3.0, -4.0]])
    np.testing.assert_array_equal(person.resize(theta, 3, 4, new),
                                  np.column_stack([theta[:, :6], new[:, 0], theta[:, 6:], new[:, 1]]))
    assert person.people_in(theta, 3) == 3 and person.dim(3, INFERRED, 3) == 9
    assert person.dim(3, belief.BeliefConfig(), 3) == 3
    with pytest.raises(ValueError):
        person.resize(theta, 3, 4)  # the new person's coordinates missing
    with pytest.raises(ValueError):
        person.people_in(theta[:, :8], 3)


def test_a_checkpoint_of_several_people_round_trips_and_fits_the_study(tmp_path):
    like = belief.init(3, jax.random.key(0), SMALL)  # the study's one-person prior
    x, y, who = _answers(5, 6, 3)
    state = belief.init(3, jax.random.key(1), SMALL, n_people=3)._replace(n_data=6)
    folder = StudyFolder(tmp_path)
    assert folder.save_belief(state, "tag")
    got, tag = read_belief(tmp_path / "checkpoints" / "belief-00006.npz")
    assert tag == "tag" and got.betas.shape == (400, 3)
    for name in ("samples", "z", "positions", "inv_mass", "betas", "lapses"):
        np.testing.assert_array_equal(getattr(got, name), getattr(state, name), err_msg=name)
    assert folder.load_belief(6, "tag", like) is not None
    assert belief_misfit(got, 6, like) is None and belief_misfit(like, 0, like) is None
    refused = {
        "z": state._replace(z=state.z[:, :8]),
        "positions": state._replace(positions=state.positions[:, :7]),
        "inv_mass": state._replace(inv_mass=np.eye(7)),
        "betas": state._replace(betas=state.betas[:300]),
        "lapses": state._replace(lapses=state.lapses[:, 0]),
        "samples": state._replace(samples=state.samples[:300]),
    }
    for name, bad in refused.items():
        assert f"{name} has shape" in belief_misfit(bad, 6, like), name
    assert "z has shape (400, 9), this study's is (400, 7)" in belief_misfit(
        state._replace(betas=state.betas[:, :2]), 6, like)  # two people's betas, three people's z
    nan = state.betas.copy()
    nan[0, 1] = np.nan
    assert "finite" in belief_misfit(state._replace(betas=nan), 6, like)
    assert "betas has shape (400, 1)" in belief_misfit(like._replace(betas=like.betas[:, None]), 0, like)
    fixed = belief.init(3, jax.random.key(0), belief.BeliefConfig(n_samples=400))  # a study of the fixed model
    assert "betas is there" in belief_misfit(state._replace(z=fixed.z, positions=fixed.positions,
                                                            inv_mass=fixed.inv_mass), 6, fixed)


@pytest.mark.slow
def test_warm_up_compiles_the_path_of_several_people():
    belief.warm_up(3, 40, INFERRED, n_people=2)
    belief.warm_up(3, 40, INFERRED)  # one person's, as before
