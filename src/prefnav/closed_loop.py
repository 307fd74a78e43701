"""The closed loop: a policy trained on the reward learned so far drives, its drives join the study's pool, the person
compares them, and the reward is learned again, round after round, before the final policy is trained on it.

A policy finds what a reward gets wrong (a crash it pays for, a timeout it does not mind); showing that behaviour
to the person is what corrects it. Round 0 is an ordinary study on the pool. Round k = 1..R: train a policy on the
posterior mean (raw units) and, for `sample_policies` posterior samples, a policy each (what other plausible rewards
would make the car do); roll out their drives in the pool's world; grow the study's pool by them
(PreferenceSession.grow: the scaling and gauge stay round 0's); answer `answers_per_round` more queries, and then
ask on, one query at a time up to `max_answers_per_round` and chosen for what they say about the signs
(`ask_on_optimizer`), while a weight's sign is unsettled: wrong in the reward, or less sure than at the round's
start (round_unsettled: the verdict's sign probabilities). Then the final policy trains on the last reward and is
evaluated. With rounds = 0 the same driver is the one-shot study.

With `carry_policy` (the default) the posterior-mean policy is one policy that goes on learning while the reward
is learned, as in Christiano et al. 2017: round k's continues round k−1's (rl.train's warm start: its network and
replay buffer, every stored reward recomputed under the new reward), the samples' policies branch off it, and the
final policy continues round R's for `final_steps` more.

Everything lives in the run folder and is resumed where it stopped:

    loop.json                 the config and the person (a rerun with another config is refused)
    trajectories/             the first pool (generated in the training world when none was given)
    study/                    the study (its pool grows: pool.jsonl, pool/round-NNN.npz)
    rounds/round-K/           weights.json (the reward the round trained on: `prefnav train --weights` takes it),
                              policy/ (a train run folder), sample-J/ (weights.json, policy/), summary.json
    rounds.jsonl              one record per finished round (what its drives revealed), appended
    final/                    weights.json, policy/, evaluate/evaluation.json
    result.json, report.md    the outcome and the verdict per round
"""

from __future__ import annotations

import contextlib
import json
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from prefnav import set_meta
from prefnav.config import strict_from_dict
from prefnav.features import FEATURE_NAMES
from prefnav.fsio import append_jsonl, atomic_write_bytes, atomic_write_json, read_jsonl
from prefnav.generation import GenerationConfig
from prefnav.named_weights import person_weights
from prefnav.progress import Progress
from prefnav.querying.acquisition import OPTIMIZERS
from prefnav.rl.evaluate import evaluate_run
from prefnav.rl.policy_drives import check_world, policy_drives
from prefnav.rl.presets import get_preset, town_run_config
from prefnav.rl.run_folder import read_run
from prefnav.rl.train import train
from prefnav.rl.train_config import BACKENDS
from prefnav.session import PreferenceSession, SessionConfig
from prefnav.set_folder import write_set_folder
from prefnav.simulated_person import answer_study, create_study, open_study
from prefnav.trajectory import TrajectorySet
from prefnav.verdict import SIGN_CONFIDENCE, pays_for_crash, probably_wrong_signed, sign_determined, wrong_signed
from prefnav.weights_file import RewardWeights, WeightsRecord, load_weights, read_weights_json, write_weights_json

EVAL_SEED = 50_000  # evaluation episode k starts from reset(seed=EVAL_SEED + k), as `prefnav evaluate`
ROLLOUT_SEED = 70_000  # the policies' query drives: seeds away from training and evaluation
SIGN_SLACK = 0.05  # a fall in a sign probability a round tolerates (the belief's own sampling noise is ≈ 0.02)
OUTCOME_WORDS = {"collision": "crashed", "timeout": "stood still until the timeout",
                 "long_time": "ran out of steps", "success": "reached the goal"}


class LoopFolderError(ValueError):
    """The run folder holds a loop with another configuration, or files that do not fit one."""


@dataclass(frozen=True)
class LoopConfig:
    """A closed loop's sizes. rounds = 0: the one-shot study (first_answers answers) and its policy."""

    rounds: int = 3
    first_answers: int = 25  # round 0's answers (its budget; with stop_at it may stop earlier)
    answers_per_round: int = 5  # each later round's answers after its drives joined the pool (its minimum)
    max_answers_per_round: int | None = 15  # ask on up to this many while a sign is unsettled (None: no more)
    ask_on_optimizer: str | None = "sign_information_rate"  # chooses the asked-on queries (None: `optimizer`)
    stop_at: float | None = None  # the stopping rule: a round may end at this expected cosine after its answers
    drives: int = 8  # the round's policy's drives added to the pool
    sample_policies: int = 1  # policies on posterior samples per round
    sample_drives: int = 4  # drives of each
    train_preset: str = "cpu"  # the task (rl.presets): its town is the pool's world
    round_steps: int = 10_000  # training budget of a round's policies
    final_steps: int = 30_000  # training budget of the final policy
    backend: str = "sbx"
    relabel: float = 0.5
    carry_policy: bool = True  # each round's policies and the final one continue the last round's policy
    eval_episodes: int = 30
    pool_size: int = 50  # the first pool, when the loop generates it
    optimizer: str = "information_rate"
    n_samples: int = 1000
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("rounds", "sample_policies"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0")
        for name in ("first_answers", "answers_per_round", "round_steps", "final_steps", "eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.max_answers_per_round is not None and self.max_answers_per_round < self.answers_per_round:
            raise ValueError("max_answers_per_round must be >= answers_per_round (or None)")
        if self.drives < 2 or (self.sample_policies and self.sample_drives < 2) or self.pool_size < 2:
            raise ValueError("drives, sample_drives and pool_size must be >= 2 (a set holds two drives or more)")
        if self.stop_at is not None and not 0 < self.stop_at < 1:
            raise ValueError(f"stop_at must be in (0, 1), got {self.stop_at}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if not 0 <= self.relabel <= 1:
            raise ValueError("relabel must be in [0, 1]")
        if self.carry_policy and not self.relabel:
            raise ValueError("carry_policy recomputes the carried replay's rewards from its φ_t, which only a goal "
                             "relabelling buffer keeps: set relabel > 0 or carry_policy off")
        for name in ("optimizer", "ask_on_optimizer"):
            value = getattr(self, name)
            if value not in OPTIMIZERS and not (name == "ask_on_optimizer" and value is None):
                raise ValueError(f"unknown {name} {value!r}; choose from {sorted(OPTIMIZERS)}")

        get_preset(self.train_preset)

    @property
    def total_answers(self) -> int:
        """The fewest answers of the whole loop (the rounds may ask on up to max_answers_per_round)."""
        return self.first_answers + self.rounds * self.answers_per_round

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> LoopConfig:
        return strict_from_dict(cls, dict(d), "loop config")


def train_config(config: LoopConfig, steps: int):
    """The TrainConfig of the loop's policies: SAC on the train preset's task, seeded by the loop."""

    return town_run_config(config.train_preset, algo="sac", seed=config.seed, steps=steps, backend=config.backend,
                           relabel=config.relabel)


def world_pool(config: LoopConfig, out: Path, progress: Callable[[int, int], None] | None = None) -> TrajectorySet:
    """The first pool: `out`'s when it holds one, else a designed pool generated in the training world there."""

    path = Path(out) / "trajectories.npz"
    if path.is_file():
        return TrajectorySet.load(path)
    town = {k: v for k, v in get_preset(config.train_preset).town.items() if not k.startswith("camera")}
    ts, _ = write_set_folder(Path(out), GenerationConfig(n=config.pool_size, town=town), config.seed,
                             {"command": "loop", "world": config.train_preset}, progress=progress)
    return ts


class LoopPerson(Protocol):
    """Who answers the loop's study: SimulatedPerson here, ui.loop_person.PagePerson for a person in the page."""

    user: str  # "sim" or "web" (study.json's user)

    def answer(self, session: PreferenceSession, study_dir: Path, study: dict[str, Any],
               on_answer: Callable[[dict[str, Any]], None]) -> None:
        """Return once the round's queries are answered (the study is done)."""

    def grow(self, session: PreferenceSession, drives: TrajectorySet | None, more: int, min_answers: int,
             note: dict[str, Any], optimizer: str | None = None) -> dict[str, Any]:
        """Grow the study's pool (PreferenceSession.grow) so that `more` answers follow."""

    def locked(self) -> contextlib.AbstractContextManager:
        """Hold while reading the session."""

    def notify(self, text: str, busy: bool, over: bool = False) -> None:
        """What the loop is doing now."""

    def answers_while_training(self) -> bool:
        """Whether the person keeps answering on the pool while a round's policy trains."""


class SimulatedPerson:
    """The study's simulated person (study.json's w*) answers each round's queries at once."""

    user = "sim"

    def answer(self, session: PreferenceSession, study_dir: Path, study: dict[str, Any],
               on_answer: Callable[[dict[str, Any]], None]) -> None:
        answer_study(session, study_dir, study, on_answer)

    def grow(self, session: PreferenceSession, drives: TrajectorySet | None, more: int, min_answers: int,
             note: dict[str, Any], optimizer: str | None = None) -> dict[str, Any]:
        """Grow the pool (None: the budget only) so that `more` answers follow, chosen by `optimizer` (None: the one
        in use)."""
        return session.grow(drives, budget=session.n_answered + more, min_answers=min_answers, note=note,
                            optimizer=optimizer)

    def locked(self) -> contextlib.AbstractContextManager:
        """Hold while reading the session (a page's person answers on another thread)."""
        return contextlib.nullcontext()

    def notify(self, text: str, busy: bool, over: bool = False) -> None:
        """What the loop is doing now (a page shows it; nobody reads it here); `over`: the loop's last word."""

    def answers_while_training(self) -> bool:
        return False  # the same answers in every arm: none beside the rounds'


def open_loop_study(out: Path, config: LoopConfig, true_weights: str, trajset: TrajectorySet | None = None,
                    user: str = "sim", progress: Progress | None = None
                    ) -> tuple[PreferenceSession, dict[str, Any]]:
    """The loop's study in out/study (created on the first pool, or reopened) after the folder's config check."""

    out = Path(out)
    # everything that can be refused is, before anything is written: the folder, the pool's world, w*, the study
    check_loop_folder(out, config, true_weights, user)
    if trajset is not None:
        check_world(trajset.meta, _spec(config, config.round_steps, (1.0,) * trajset.d))
    person_weights(true_weights, trajset.feature_names if trajset is not None else FEATURE_NAMES, config.seed)
    session_config = SessionConfig(n_queries=config.first_answers, stop_at=config.stop_at, optimizer=config.optimizer,
                                   n_samples=config.n_samples, seed=config.seed)
    _check_or_write_config(out, config, true_weights, user)
    tick = progress or (lambda stage, n, total: None)
    pool = trajset if trajset is not None else world_pool(
        config, out / "trajectories", lambda n, total: tick("generating the pool", n, total))
    check_world(pool.meta, _spec(config, config.round_steps, (1.0,) * pool.d))
    study_dir = out / "study"
    if (study_dir / "config.json").is_file():
        return open_study(study_dir)
    return create_study(study_dir, pool, session_config, true_weights, user=user)


def loop_growth(session: PreferenceSession, k: int) -> dict[str, Any] | None:
    """The pool record that added round k's drives (None: not yet)."""
    for rec in session.pool_rounds:
        if rec.get("note", {}).get("loop_round") == k:
            return rec
    return None


def round_unsettled(names, p_before, p_after, slack: float = SIGN_SLACK) -> list[str]:
    """The weights whose sign a round has not settled: the reward has it wrong (implied-sign probability below 1/2:
    it pays for what the feature penalises, the verdict's sign warning), or the round's answers left it less sure
    than at the round's start (below min(its start, SIGN_CONFIDENCE) − slack). A round asks on while any remain.
    NaN after: a reference weight (no sign); NaN before: nothing to fall from."""
    out = []
    for n, a, b in zip(names, p_before, p_after, strict=True):
        if not np.isfinite(b):
            continue
        if probably_wrong_signed(b) or (np.isfinite(a) and b < min(a, SIGN_CONFIDENCE) - slack):
            out.append(n)
    return out


def run_loop(out: Path, config: LoopConfig, true_weights: str, trajset: TrajectorySet | None = None, *,
             log: Callable[[str], None] = lambda s: None,
             progress: Progress | None = None, person: LoopPerson | None = None,
             session: PreferenceSession | None = None) -> dict[str, Any]:
    """The whole loop in `out` (resumed where it stopped); returns result.json's content. `trajset`: the first pool
    (default: generated in the training world). `person` answers (default: the simulated person of w*
    `true_weights`); a page's person (ui.loop_person.PagePerson) comes with the `session` it serves, opened by
    open_loop_study."""
    out = Path(out)
    person = person if person is not None else SimulatedPerson()
    if session is None:
        session, study = open_loop_study(out, config, true_weights, trajset, person.user, progress)
    else:
        study = json.loads((out / "study" / "study.json").read_text())
    for line in session.dropped_warnings():  # a torn last line the study's open cut: said, not hidden
        log(line)
    try:
        return _rounds(out, config, session, study, person, log, progress)
    finally:
        if person.user == "sim":
            session.close()


def _rounds(out: Path, config: LoopConfig, session: PreferenceSession, study: dict[str, Any], person: LoopPerson,
            log: Callable[[str], None], progress: Progress | None) -> dict[str, Any]:
    tick = progress or (lambda stage, n, total: None)
    study_dir = out / "study"

    def on_answer(row: dict[str, Any]) -> None:
        tick("answers", row["n_answers"], session.n_queries)

    with person.locked():
        first = not session.pool_rounds
    if first:
        person.notify("Round 0: compare the drives of the first pool.", busy=False)
        person.answer(session, study_dir, study, on_answer)
        with person.locked():
            log(f"round 0: {session.n_answered} answers on {session.trajset.n} drives")
    done = {int(r["round"]) for r in read_jsonl(out / "rounds.jsonl")[0]} if (out / "rounds.jsonl").is_file() \
        else set()
    for k in range(1, config.rounds + 1):
        if k in done:
            continue
        t0, cpu0 = time.perf_counter(), time.process_time()
        rdir = out / "rounds" / f"round-{k}"
        with person.locked():
            before = _snapshot(session, rdir / "weights.json")
            grown = loop_growth(session, k) is not None
            extend = person.answers_while_training() and not grown and not any(
                r.get("note", {}).get("while_training") == k for r in session.pool_rounds)
            samples, scaling, meta = session.reference_samples(), session.scaling, session.trajset.meta
        if not grown:
            if extend:
                person.grow(session, None, config.answers_per_round, config.answers_per_round, {"while_training": k},
                            config.optimizer)
            person.notify(f"Round {k}: a policy is training on the reward learned from the answers so far, then "
                        "it drives; its drives join the pool when it is done. You can keep answering.", busy=True)
            drives = _round_drives(config, samples, scaling, meta, rdir, k, tick, log)
            person.grow(session, drives, config.answers_per_round, config.answers_per_round, {"loop_round": k},
                        config.optimizer)
            person.notify(f"Round {k}: {drives.n} drives of the policies trained on your reward so far joined "
                        "the pool.", busy=False)
        person.answer(session, study_dir, study, on_answer)
        _ask_on(config, session, k, before, person, study_dir, study, on_answer)
        with person.locked():
            summary = round_summary(session, k, before, wall_s=time.perf_counter() - t0,
                                    cpu_s=time.process_time() - cpu0)
        atomic_write_json(rdir / "summary.json", summary)
        append_jsonl(out / "rounds.jsonl", summary)
        log(summary["line"])
    with person.locked():
        short = not session.done
    if short:  # every round is recorded, yet the study lost its last answer since (a torn line cut): ask it again
        person.answer(session, study_dir, study, on_answer)
    person.notify("The final policy is training on the reward learned from every answer.", busy=True)
    result = _final(out, config, session, person, tick, log)
    person.notify(f"Done: the final policy reached the goal in {result['success_rate']:.0%} of its evaluation "
                f"drives. The report is {out / 'report.md'}.", busy=False, over=True)
    return result


def _start_probabilities(before: WeightsRecord, d: int) -> list[float]:
    """The implied-sign probabilities at a round's start (its weights.json; NaN for a reference weight)."""
    start = before.implied_sign_probability if before.implied_sign_probability is not None else [None] * d
    return [np.nan if v is None else float(v) for v in start]


def _ask_on(config: LoopConfig, session: PreferenceSession, k: int, before: WeightsRecord, person,
            study_dir: Path, study: dict[str, Any], on_answer) -> None:
    """Round k's answers past its minimum: one more query at a time while round_unsettled names a weight, up to
    max_answers_per_round (all read from the session, so a resumed round asks exactly as many)."""
    if config.max_answers_per_round is None:
        return
    while True:
        with person.locked():
            est = session.estimate()
            names = list(est.names)
            unsettled = round_unsettled(names, _start_probabilities(before, len(names)),
                                        [float(v) for v in est.implied_sign_probability])
            n_round = session.n_answered - int(loop_growth(session, k)["n_answered"])
        if not unsettled or n_round >= config.max_answers_per_round:
            return
        person.grow(session, None, 1, 1, {"loop_round_more": k, "unsettled": unsettled}, config.ask_on_optimizer)
        person.notify(f"Round {k}: one more question: the reward learned so far is not yet sure whether "
                    f"{' and '.join(unsettled)} should count for or against a drive.", busy=False)
        person.answer(session, study_dir, study, on_answer)


def check_loop_folder(out: Path, config: LoopConfig, true_weights: str, user: str = "sim") -> bool:
    """Whether `out` holds this loop (True), or nothing yet (False); LoopFolderError for another loop or files that
    are not a loop's. Writes nothing."""
    record = _folder_record(config, true_weights, user)
    path = Path(out) / "loop.json"
    if path.is_file():
        try:
            held = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise LoopFolderError(f"{path} is unreadable ({exc})") from exc
        held.get("config", {}).setdefault("carry_policy", False)  # a folder from before: its policies started afresh
        if held != record:
            raise LoopFolderError(f"{out} holds a loop with another configuration ({path}); resume it with the same "
                                  "settings or choose a new folder")
        return True
    if Path(out).is_dir() and any(Path(out).iterdir()):
        raise LoopFolderError(f"{out} is not empty and holds no loop: choose a new folder")
    return False


def _check_or_write_config(out: Path, config: LoopConfig, true_weights: str, user: str = "sim") -> None:
    if check_loop_folder(out, config, true_weights, user):
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "loop.json", _folder_record(config, true_weights, user))


def _folder_record(config: LoopConfig, true_weights: str, user: str) -> dict[str, Any]:
    """loop.json: what a loop folder holds (its config and its person)."""
    return {"kind": "closed_loop", "config": config.to_dict(), "true_weights": true_weights, "user": user}


def _spec(config: LoopConfig, steps: int, w_raw):
    """The EnvSpec of the loop's policies (any reward: for the world check)."""
    return train_config(config, steps).env_spec(tuple(w_raw))


def _snapshot(session: PreferenceSession, path: Path) -> WeightsRecord:
    """The reward a round trains on (the study's weights.json before the round's drives), kept in the round."""
    if not path.is_file():
        write_weights_json(path, session.weights_json())
    return read_weights_json(path)


def train_policy(config: LoopConfig, steps: int, weights, folder: Path, source: str, label: str, tick,
                 warm_start: Path | None = None) -> Any:
    """Train (or resume, or reuse a finished) SAC run in `folder`, continuing the finished run `warm_start` when
    given (rl.train: its policy and replay, the rewards recomputed for `weights`); returns the run and its best
    (else final) model."""

    if not (folder / "final.json").is_file():
        train(train_config(config, steps), weights, folder, resume=True, weights_source=source,
              progress=lambda n, total: tick(label, n, total), warm_start=warm_start)
    best = folder / "best_model.zip"
    return read_run(folder), best if best.is_file() else folder / "final_model.zip"


def carried_policy(config: LoopConfig, rounds_dir: Path, k: int) -> Path | None:
    """The run a policy after round k continues: round k's posterior-mean policy (None: round 0, which trains
    none, or carry_policy off). The round policies are then one policy trained on, round after round, on the reward
    as it is learned (Christiano et al. 2017); the samples' policies branch off the same one."""
    return rounds_dir / f"round-{k}" / "policy" if config.carry_policy and k >= 1 else None


def _round_drives(config: LoopConfig, samples: np.ndarray, scaling, meta: Mapping[str, Any], rdir: Path, k: int,
                  tick, log) -> TrajectorySet:
    """Round k's new drives: its policy's on the posterior mean, then each posterior sample's policy's."""

    base = ROLLOUT_SEED + 1000 * k
    warm = carried_policy(config, rdir.parent, k - 1)
    mean = load_weights(rdir / "weights.json", allow_incomplete=True, feature_names=FEATURE_NAMES)
    run, model_path = train_policy(config, config.round_steps, mean, rdir / "policy", f"round {k} posterior mean",
                                   f"round {k}: policy", tick, warm)
    drives = policy_drives(run.load_model(model_path), run.spec, range(base, base + config.drives),
                           f"loop_policy_r{k}", meta)
    rng = np.random.default_rng([config.seed, 13, k])
    for j in range(1, config.sample_policies + 1):
        w_scaled = samples[int(rng.integers(len(samples)))]
        w = RewardWeights(tuple(scaling.to_raw(w_scaled)), f"round {k} posterior sample {j}",
                          FEATURE_NAMES)
        sdir = rdir / f"sample-{j}"
        if not (sdir / "weights.json").is_file():
            atomic_write_json(sdir / "weights.json", {**w.to_json(), "w_scaled": w_scaled.tolist(), "complete": True})
        w = load_weights(sdir / "weights.json", feature_names=FEATURE_NAMES)  # as written, after a resume too
        run_j, path_j = train_policy(config, config.round_steps, w, sdir / "policy", w.source,
                                     f"round {k}: sample {j}", tick, warm)
        seeds = range(base + 100 * j, base + 100 * j + config.sample_drives)
        drives = drives.concat(policy_drives(run_j.load_model(path_j), run_j.spec, seeds, f"loop_sample_r{k}",
                                             meta))
    log(f"round {k}: {drives.n} new drives ({dict(Counter(drives.outcomes))})")
    return drives


def round_summary(session: PreferenceSession, k: int, before: WeightsRecord, wall_s: float,
                  cpu_s: float) -> dict[str, Any]:
    """What round k's drives revealed and what its answers settled, as numbers and one line."""
    rec = loop_growth(session, k)
    lo, n_added = int(rec["n_before"]), int(rec["n_added"])
    kinds = session.trajset.kinds[lo:lo + n_added]
    outcomes = session.trajset.outcomes[lo:lo + n_added]
    by_kind: dict[str, dict[str, int]] = {}
    for kind, outcome in zip(kinds, outcomes, strict=True):
        by_kind.setdefault(kind, Counter())[outcome or "none"] += 1
    new_answers = session.answers[int(rec["n_answered"]):]  # the round's own, and those it asked on
    asked_new = sum(1 for q, _ in new_answers if q.a >= lo or q.b >= lo)
    est = session.estimate()
    names = list(est.names)
    p_before = _start_probabilities(before, len(names))
    p_after = [float(v) for v in est.implied_sign_probability]
    wrong = set_meta.wrong_sign_means(session.trajset.meta, names)
    settled = [n for n, a, b in zip(names, p_before, p_after, strict=True)
               if sign_determined(b) and not sign_determined(a)]
    still_wrong = [n for n, b in zip(names, p_after, strict=True) if probably_wrong_signed(b)]
    policy_kind = f"loop_policy_r{k}"
    own = by_kind.get(policy_kind, Counter())
    n_own = sum(own.values())
    failure = max((o for o in own if o != "success"), key=lambda o: own[o], default=None)
    parts = [f"round {k}:"]
    if failure is not None:
        parts.append(f"the policy {OUTCOME_WORDS.get(failure, failure)} in {own[failure]} of {n_own} drives")
    else:
        parts.append(f"the policy reached the goal in all {n_own} drives")
    samples = Counter()
    for kind, c in by_kind.items():
        if kind != policy_kind:
            samples.update(c)
    if samples:
        n_s = sum(samples.values())
        parts[-1] += (f" (the posterior samples' policies: {samples.get('collision', 0)} crashes, "
                      f"{samples.get('success', 0)} arrivals in {n_s})")
    parts[-1] += ";"
    more = [r for r in session.pool_rounds if r.get("note", {}).get("loop_round_more") == k]
    asked_on = sorted({n for r in more for n in r["note"].get("unsettled", [])})
    parts.append(f"{len(new_answers)} answers, {asked_new} of them about the new drives"
                 + (f" ({len(more)} asked on while the sign of {', '.join(asked_on)} was unsettled)" if more else "")
                 + ";")
    if settled:
        parts.append("after them the sign of " + ", ".join(
            f"{n} (P {p_after[names.index(n)]:.2f}, was {p_before[names.index(n)]:.2f})" for n in settled)
                     + " is determined")
    else:
        parts.append("no weight's sign became determined")
    if still_wrong:
        parts.append("; the reward still " + ", ".join(f"{wrong.get(n, f'has a wrong-signed {n} weight')}"
                                                       for n in still_wrong))
    line = " ".join(parts).replace(" ;", ";") + "."
    return {"round": k, "line": line, "new_drives": n_added, "outcomes": {k2: dict(v) for k2, v in by_kind.items()},
            "answers": len(new_answers), "answers_about_new_drives": asked_new, "asked_on": len(more),
            "asked_on_for": asked_on,
            "implied_sign_probability_before": p_before, "implied_sign_probability": p_after,
            "settled": settled, "wrong_signed": still_wrong, "w_raw": est.w_raw.tolist(),
            "feature_names": names, "wall_s": wall_s, "cpu_s": cpu_s}


def outcome_record(ev: Mapping[str, Any], names, w_raw, meta: Mapping[str, Any]) -> dict[str, Any]:
    """result.json's account of a final policy and its reward: the evaluation's success, collisions and length,
    the weights, and whether they pay for a crash or have any sign other than the set implies."""
    return {"success_rate": float(ev["success_rate"]), "collision_rate": float(ev.get("collision_rate", np.nan)),
            "mean_length": float(ev["mean_length"]), "w_raw": list(w_raw), "feature_names": list(names),
            "pays_for_crash": pays_for_crash(names, w_raw, meta), "wrong_signed": wrong_signed(names, w_raw, meta)}


def _final(out: Path, config: LoopConfig, session: PreferenceSession, person, tick, log) -> dict[str, Any]:
    fdir = out / "final"
    if not (fdir / "weights.json").is_file():
        with person.locked():
            write_weights_json(fdir / "weights.json", session.weights_json())
    else:
        with person.locked():
            _refuse_stale_final(fdir, session, out / "study")
    weights = load_weights(fdir / "weights.json", allow_incomplete=True, feature_names=FEATURE_NAMES)
    _, model_path = train_policy(config, config.final_steps, weights, fdir / "policy", "final reward", "final policy",
                                 tick, carried_policy(config, out / "rounds", config.rounds))
    ev_path = fdir / "evaluate" / "evaluation.json"
    ev = json.loads(ev_path.read_text()) if ev_path.is_file() else evaluate_run(
        model_path, config.eval_episodes, EVAL_SEED, fdir / "evaluate", videos=0)
    w = read_weights_json(fdir / "weights.json")
    with person.locked():
        meta = session.trajset.meta
    rounds = read_jsonl(out / "rounds.jsonl")[0] if (out / "rounds.jsonl").is_file() else []
    if w.verdict is None:
        raise LoopFolderError(f"{fdir / 'weights.json'}: no verdict (a study from before verdicts)")
    result = {"rounds": config.rounds, "answers": int(w.n_answers), "pool": int(w.n_trajectories or 0),
              **outcome_record(ev, w.feature_names, w.w_raw, meta),
              "verdict": w.verdict.lines, "warnings": w.verdict.warnings,
              "round_wall_s": [r["wall_s"] for r in rounds], "round_lines": [r["line"] for r in rounds]}
    atomic_write_json(out / "result.json", result)
    atomic_write_bytes(out / "report.md", report(result).encode())
    log(f"final policy: success {result['success_rate']:.2f} on {config.eval_episodes} episodes")
    return result


def _refuse_stale_final(fdir: Path, session: PreferenceSession, study_dir: Path) -> None:
    """LoopFolderError unless final/weights.json is the reward of the study's answers as they stand (their count and
    w_raw): the final policy and its evaluation were made from it, and must not outlive a change to the log."""
    w, est = read_weights_json(fdir / "weights.json"), session.estimate()
    if w.n_answers == session.n_answered and np.allclose(w.w_raw, est.w_raw, rtol=1e-6, atol=1e-12):
        return
    raise LoopFolderError(f"{fdir / 'weights.json'} is the reward of {w.n_answers} answers, but the study in "
                          f"{study_dir} now holds {session.n_answered} with another reward (its log changed since the "
                          f"final policy was trained): move {fdir}, result.json and report.md aside and rerun to "
                          "train and evaluate the final policy on the study's answers")


def report(result: Mapping[str, Any]) -> str:
    """report.md: the rounds, what each revealed, the final reward's verdict and its policy's evaluation."""
    lines = [f"# Closed loop: {result['rounds']} rounds, {result['answers']} answers, {result['pool']} drives", ""]
    lines += [f"- {line}" for line in result["round_lines"]] or ["- one-shot: no rounds"]
    lines += ["", "## The final reward", ""]
    lines += [f"- {n}: {w:+.4g}" for n, w in zip(result["feature_names"], result["w_raw"], strict=True)]
    lines += [""] + [f"{v}" for v in result["verdict"]]
    if result["pays_for_crash"]:
        lines.append("\n**The final reward pays for a crash.**")
    lines += ["", "## The final policy", "",
              f"success {result['success_rate']:.2f}, collisions {result['collision_rate']:.2f}, mean length "
              f"{result['mean_length']:.0f} steps", ""]
    return "\n".join(lines)
