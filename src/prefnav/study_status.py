"""A study of several people as its researcher sees it: each participant's progress, pace, consistency and agreement
with the pooled reward, who is flagged, and the pooled verdict (the researcher's page, `prefnav status`, and
weights.json's participants section).

Agreement is a model comparison per participant (learning.agreement): do their answers follow the pooled reward
(without their own answers, with their own β and lapse rate), a reward of their own, or coin flips? A participant
is flagged when the pooled reward is the less probable explanation (agreement.flags): "random" when coin flips
explain them at least as well as a reward of their own, or their newest RECENT answers lean to coin flips (someone
who stopped paying attention), else "differs". The pooled reward may be recomputed without anyone (`exclude`).
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

import numpy as np

from prefnav import participants as participants_mod
from prefnav.learning import agreement
from prefnav.learning import person as person_mod
from prefnav.study_log import Skip

__all__ = ["RECENT", "participant_rows", "status", "summary_line"]

RECENT = 10  # a participant's newest answers checked on their own for coin flips (attention that lapsed)
SEED = 7  # the Monte Carlo draws' seed (with the participant's place): the same logs give the same figures


def _person(session: Any, belief: Any, people: tuple[str | None, ...], name: str | None
            ) -> person_mod.PersonEstimate | None:
    """The participant's β and ε under the pooled belief (None before their first answer or with the fixed
    model)."""
    if belief.betas is None or name not in people:
        return None
    if np.ndim(belief.betas) == 1:
        return person_mod.estimate(belief.betas, belief.lapses) if people == (name,) else None
    k = people.index(name)
    return person_mod.estimate(belief.betas[:, k], belief.lapses[:, k])


def without_person(belief: Any, k: int | None, x: np.ndarray, y: np.ndarray, delta: float,
                   rng: np.random.Generator) -> np.ndarray:
    """(M, d) draws of the pooled posterior of w without person k's answers (x, y), by importance weights
    1 / L_k(w, β_k, ε_k) on the joint draws (truncated at √M times their mean, Ionides 2008) and systematic
    resampling: each person is compared with what the others' answers say, not with a reward their own answers
    pulled toward them. With the fixed person model or no answers, the pooled draws themselves."""
    w = np.asarray(belief.samples, np.float64)
    if k is None or not len(y) or belief.betas is None:
        return w
    betas = belief.betas if np.ndim(belief.betas) == 1 else belief.betas[:, k]
    lapses = belief.lapses if np.ndim(belief.lapses) == 1 else belief.lapses[:, k]
    logw = -agreement.loglik_per_draw(w, betas, lapses, x, y, delta)
    wt = np.exp(logw - logw.max())
    wt = np.minimum(wt, wt.mean() * np.sqrt(len(wt)))
    cdf = np.cumsum(wt / wt.sum())
    idx = np.searchsorted(cdf, (rng.random() + np.arange(len(w))) / len(w))
    return w[np.minimum(idx, len(w) - 1)]


def _evidence_json(ev: agreement.PersonEvidence) -> dict[str, Any]:
    def num(v: float) -> float | None:
        return None if not np.isfinite(v) else round(float(v), 4)

    return {"n": ev.n, "log_shared": num(ev.log_shared), "log_own": num(ev.log_own),
            "log_random": num(ev.log_random), "p_shared": num(ev.p_shared), "p_own": num(ev.p_own),
            "p_random": num(ev.p_random),
            "cosine": num(ev.cosine), "cosine_90": [num(v) for v in ev.cosine_90], "sign_match": num(ev.sign_match),
            "ess": num(ev.ess)}


def participant_rows(session: Any, registry: participants_mod.Registry, exclude: Collection[str] = ()
                     ) -> list[dict[str, Any]]:
    """One record per participant (invited ones in the order invited, then anyone else the logs name): answers,
    skips, seconds, attention checks, fitted β and ε, agreement with the pooled reward (without `exclude`), flags."""
    belief = session.belief_without(exclude)[0] if exclude else session.belief
    people = tuple(dict.fromkeys(w for w in session.answered_by() if w not in set(exclude))) if exclude \
        else session.people
    named = list(registry.names) + [w for w in session.asked_to_names() if w not in registry.names]
    delta = float(session.belief_config.delta)
    learned = [n for n, k in zip(session.trajset.feature_names, session.learned_mask, strict=True) if k]
    settle = [learned.index(n) for n in session.settle_names if n in learned]
    prior = session.belief_config
    checks = session.attention_checks() if session.config.check_every else None
    rows = []
    for place, name in enumerate(named):
        p = registry.get(name)
        data = session.answer_data(name)
        rng = np.random.default_rng([SEED, place])
        kw = dict(delta=delta, settle=settle, beta_prior=(prior.beta_prior_mean, prior.beta_prior_sd),
                  lapse_prior=(prior.lapse_prior_a, prior.lapse_prior_b))
        k = people.index(name) if name in people and np.ndim(belief.betas) == 2 else None
        others = without_person(belief, k, data.x, data.y, delta, rng)
        ev = agreement.person_evidence(data.x, data.y, others, rng, **kw)
        recent = (agreement.person_evidence(data.x[-RECENT:], data.y[-RECENT:], others, rng, **kw)
                  if len(data.y) > RECENT else ev)
        flags = list(agreement.flags(ev, recent if len(data.y) > RECENT else None))
        mine = session.shown_by(name)
        seconds = [a.seconds for a in mine if a.seconds is not None]
        person = _person(session, belief, people, name)
        own = session.learned_to_weights(ev.own_mean) if ev.own_mean is not None else None
        row: dict[str, Any] = {
            "name": name, "active": p.active if p is not None else False,
            "invited": p.invited if p is not None else None, "revoked": p.revoked if p is not None else None,
            "excluded": name in set(exclude),
            "n_answered": int(len(data.y)), "n_skipped": sum(1 for a in mine if isinstance(a, Skip)),
            "seconds_total": round(float(sum(seconds)), 3),
            "seconds_median": round(float(np.median(seconds)), 3) if seconds else None,
            "pending_query": next((int(q.id) for q in session.pending(name)), None),
            "beta": None if person is None else round(person.beta, 4),
            "beta_90": None if person is None else [round(v, 4) for v in person.beta_90],
            "lapse": None if person is None else round(person.lapse, 4),
            "lapse_90": None if person is None else [round(v, 4) for v in person.lapse_90],
            "agreement": _evidence_json(ev), "recent": _evidence_json(recent),
            # their own reward: the "own" model's posterior mean direction (one w per person beside the pooled one)
            "w_own_scaled": None if own is None else [round(float(v), 6) for v in own[0]],
            "w_own_raw": None if own is None else [float(v) for v in own[1]],
            "flags": sorted(set(flags)),
        }
        if checks is not None:
            own = set(session.asked_to_ids(name))
            row["attention_checks"] = {k: len([q for q in getattr(checks, k) if q in own])
                                       for k in ("asked", "answered", "passed", "failed")}
        rows.append(row)
    return rows


def summary_line(rows: list[dict[str, Any]]) -> str:
    """One sentence on who is flagged: the verdict's line for the participants."""
    random = [r["name"] for r in rows if "random" in r["flags"]]
    differ = [r["name"] for r in rows if "differs" in r["flags"]]
    if not random and not differ:
        return f"All {len(rows)} participants answer consistently with the pooled reward (none flagged)."
    parts = []
    if random:
        parts.append(f"{', '.join(random)} {'answers' if len(random) == 1 else 'answer'} as if at random")
    if differ:
        parts.append(f"{', '.join(differ)} {'prefers' if len(differ) == 1 else 'prefer'} a reward of their own")
    names = ",".join(random + differ)
    return (f"Warning: {'; '.join(parts)}. The pooled reward without them: `prefnav status RUN --exclude {names}`.")


def status(session: Any, registry: participants_mod.Registry, exclude: Collection[str] = ()) -> dict[str, Any]:
    """The researcher's view of the study now (JSON): the pooled study's progress and estimate (without `exclude`)
    and one record per participant."""
    est = session.estimate(exclude=exclude) if exclude else session.estimate()
    rows = participant_rows(session, registry, exclude)
    return {
        "n_answered": int(session.n_answered), "n_queries": int(session.n_queries), "done": bool(session.done),
        "stopped_because": session.stopped_because, "target_met": bool(session.target_met),
        "expected_cosine": round(float(est.expected_cosine), 4), "more_answers": session.more_answers,
        "excluded": sorted(exclude), "n_pooled": int(est.n_answers),
        "pooled": {"names": list(est.names), "mean": [round(float(v), 4) for v in est.mean],
                   "w_raw": [float(v) for v in est.w_raw],
                   "sign_probability": [None if not np.isfinite(v) else round(float(v), 4)
                                        for v in est.sign_probability]},
        "participants": rows, "line": summary_line(rows),
        "flagged": [r["name"] for r in rows if r["flags"]],
    }
