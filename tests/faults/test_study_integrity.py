"""Records the session never writes are refused on open, and `prefnav check` compares what is derived (weights.json,
checkpoints, metrics, config.json's scale) with the logs; `--repair` rebuilds only derived files."""

import json

import numpy as np
import pytest

from prefnav.cli import main
from prefnav.features import unit
from prefnav.learning.users import SoftmaxUser
from prefnav.session import PreferenceSession, RunFolderError, SessionConfig
from prefnav.trajectory import synthetic_set

# settle_signs=(): the target is the expected cosine alone (these studies' targets are reached in a few answers)
FAST = dict(n_samples=200, scale_features=False, settle_signs=())
USER = SoftmaxUser(unit(np.arange(1.0, 7.0)))


def _answer(s, n, seed=0):
    phi = s.scaling.apply(s.trajset.phi)
    for _ in range(n):
        q = s.ask()
        s.tell(q.id, USER.answer(phi[q.a] - phi[q.b], np.random.default_rng([seed, 11, q.id])))


def _records(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _write(path, recs):
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))


def _refused(run, match, capsys):
    """open refuses the folder with one line naming `match`, and so do `learn --resume` and `check`."""
    with pytest.raises(RunFolderError, match=match):
        PreferenceSession.open(run)
    assert main(["check", str(run)]) == 2
    out = capsys.readouterr().out
    assert "unreadable" in out and "Traceback" not in out


def _study(tmp_path, n_answers=5, **config):
    ts = synthetic_set(10, 6, np.random.default_rng(0))
    s = PreferenceSession.create(tmp_path / "run", ts, SessionConfig(**{"n_queries": 8, **FAST, **config}))
    _answer(s, n_answers)
    return s


# ------------------------------------------------------------------------------------------------- 4: answers.jsonl
def test_an_answer_to_a_skipped_query_is_refused(tmp_path, capsys):
    s = _study(tmp_path, 2)
    q = s.ask()
    s.skip(q.id)
    s.close()
    path = tmp_path / "run" / "answers.jsonl"
    recs = _records(path)
    _write(path, recs + [{**recs[0], "type": "answer", "seq": len(recs), "query_id": q.id, "a": q.a, "b": q.b,
                          "answer": 1}])
    _refused(tmp_path / "run", f"answers query {q.id}, which was skipped", capsys)


def test_an_answer_showing_other_drives_than_its_query_is_refused(tmp_path, capsys):
    _study(tmp_path, 3).close()
    path = tmp_path / "run" / "answers.jsonl"
    recs = _records(path)
    recs[1]["a"], recs[1]["b"] = recs[1]["b"], recs[1]["a"]
    _write(path, recs)
    _refused(tmp_path / "run", "shows other drives than query 1", capsys)


def test_a_forged_continue_and_finish_before_the_target_is_refused(tmp_path, capsys):
    s = _study(tmp_path, 3, stop_at=0.999)
    assert not s.done and s.expected_cosine < 0.999
    s.close()
    path = tmp_path / "run" / "answers.jsonl"
    recs = _records(path)
    _write(path, recs + [{"type": "continue", "seq": 3, "n_answered": 3, "time": 0.0},
                         {"type": "finish", "seq": 4, "n_answered": 3, "time": 0.0}])
    _refused(tmp_path / "run", "goes on past a target the study had not met", capsys)


def _gone_on_and_finished(tmp_path):
    """A study that met its target, went on for one answer and was finished by the person."""
    s = _study(tmp_path, 0, stop_at=0.3, n_queries=10)
    while not s.done:
        _answer(s, 1)
    assert s.stopped_because == "target"
    s.go_on()
    _answer(s, 1)
    s.finish()
    n, mean = s.n_answered, s.estimate().mean
    s.close()
    return tmp_path / "run", n, mean


def test_a_real_continue_and_finish_open_and_a_second_finish_is_refused(tmp_path, capsys):
    run, n, mean = _gone_on_and_finished(tmp_path)
    s = PreferenceSession.open(run)  # the continue is checked on the belief, and holds
    assert s.stopped_because == "person" and s.n_answered == n
    np.testing.assert_array_equal(s.estimate().mean, mean)
    s.close()
    path = run / "answers.jsonl"
    recs = _records(path)
    _write(path, recs + [{**recs[-1], "seq": recs[-1]["seq"] + 1}])
    _refused(run, "or was finished", capsys)


# ----------------------------------------------------------------------------------- 5: pool.jsonl and the budget
def _grown(tmp_path, growths=1):
    s = _study(tmp_path, 2, n_queries=3)
    for k in range(growths):
        s.grow(synthetic_set(3, 6, np.random.default_rng(1 + k)), budget=4 + k, min_answers=1)
        _answer(s, 1)
    s.close()
    return tmp_path / "run"


@pytest.mark.parametrize("edit,match", [
    (lambda r: [{**r[0], "min_answers": -5}, r[1]], "negative count"),
    (lambda r: [r[0], {**r[1], "seq": 999}], "beyond the answers log"),
    (lambda r: [{**r[0], "budget": 1}, r[1]], "budget below the 2 answers given"),
    (lambda r: [{**r[0], "n_answered": 1}, r[1]], "does not fit the answers log"),
    (lambda r: [r[0], {**r[1], "seq": 1}], "before the growth before it"),
])
def test_a_growth_the_session_never_writes_is_refused(tmp_path, capsys, edit, match):
    run = _grown(tmp_path, growths=2)
    assert PreferenceSession.open(run).n_answered == 4
    _write(run / "pool.jsonl", edit(_records(run / "pool.jsonl")))
    _refused(run, match, capsys)


def test_a_config_budget_below_the_answers_given_is_refused(tmp_path, capsys):
    _study(tmp_path, 5).close()
    cfg = json.loads((tmp_path / "run" / "config.json").read_text())
    cfg["session"]["n_queries"] = 3
    (tmp_path / "run" / "config.json").write_text(json.dumps(cfg))
    _refused(tmp_path / "run", r"after the budget of 3 answers \(config.json", capsys)


# ------------------------------------------------------------------------------------------------ 8: query ids
def test_query_ids_run_in_order_so_a_renumbered_pending_query_is_refused(tmp_path, capsys):
    s = _study(tmp_path, 5)
    assert s.ask().id == 5  # pending
    s.close()
    path = tmp_path / "run" / "queries.jsonl"
    recs = _records(path)
    _write(path, recs[:-1] + [{**recs[-1], "id": 6}])
    _refused(tmp_path / "run", "ids run 0, 1, 2", capsys)
    assert main(["learn", "--resume", "--out", str(tmp_path / "run")]) == 2
    assert len(_records(path)) == 6  # nothing written


# ------------------------------------------------------------------------------------------ 6: check compares results
def _complete(tmp_path, **config):
    s = _study(tmp_path, 4, n_queries=4, **config)
    assert s.done
    s.write_weights()
    s.close()
    return tmp_path / "run"


def _check(run, capsys):
    rc = main(["check", str(run)])
    return rc, capsys.readouterr().out


@pytest.mark.parametrize("field", ["w_raw", "w_scaled"])
def test_check_compares_weights_json_with_the_estimate_and_repair_rewrites_it(tmp_path, capsys, field):
    run = _complete(tmp_path)
    w = json.loads((run / "weights.json").read_text())
    (run / "weights.json").write_text(json.dumps({**w, field: [-v for v in w[field]]}))
    rc, out = _check(run, capsys)
    assert rc == 1 and f"does not match the estimate recomputed from the logs ({field}." in out
    answers = (run / "answers.jsonl").read_bytes()
    assert main(["check", str(run), "--repair"]) == 0
    assert json.loads((run / "weights.json").read_text()) == w and (run / "answers.jsonl").read_bytes() == answers


def test_a_complete_study_without_weights_json_is_a_problem_repair_writes_it(tmp_path, capsys):
    run = _complete(tmp_path)
    w = json.loads((run / "weights.json").read_text())
    (run / "weights.json").unlink()
    rc, out = _check(run, capsys)
    assert rc == 1 and "complete but has no weights.json" in out
    assert main(["check", str(run), "--repair"]) == 0
    assert json.loads((run / "weights.json").read_text()) == w


def test_check_refits_the_scale_from_the_first_pool(tmp_path, capsys):
    run = _complete(tmp_path, scale_features=True)
    assert _check(run, capsys)[0] == 0
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "scale": [3 * v for v in cfg["scale"]]}))
    rc, out = _check(run, capsys)
    assert rc == 1 and "config.json: scale" in out and "is not the one the trajectories give" in out


def test_check_counts_a_simulated_studys_metrics_and_repair_rebuilds_them(tmp_path, capsys):
    run = tmp_path / "sim"
    assert main(["learn", "--synthetic", "10", "--queries", "4", "--samples", "200", "--out", str(run)]) == 0
    assert _check(run, capsys)[0] == 0
    lines = (run / "metrics.jsonl").read_text().splitlines()
    full = [json.loads(ln)["cos_mean"] for ln in lines]
    (run / "metrics.jsonl").write_text("\n".join(lines[:1] + lines[2:] + [lines[-1].replace(
        '"n_answers": 4', '"n_answers": 7')]) + "\n")
    rc, out = _check(run, capsys)
    assert rc == 1 and "no row for answers [2]" in out and "answer counts ['7']" in out
    assert main(["check", str(run), "--repair"]) == 0
    rows = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["n_answers"] for r in rows] == [1, 2, 3, 4]
    np.testing.assert_allclose([r["cos_mean"] for r in rows], full, rtol=1e-12)


# ------------------------------------------------------------------------------------------ 7: checkpoint shapes
def _reshaped(path, **arrays):
    """The checkpoint at path, with the same tag, some arrays replaced."""
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    data.update(arrays)
    with open(path, "wb") as f:
        np.savez(f, **data)


@pytest.mark.parametrize("which", ["samples", "inv_mass", "n_data"])
def test_a_checkpoint_of_the_wrong_shape_is_recomputed_reported_and_removed(tmp_path, capsys, which):
    run = tmp_path / "run"
    learn = ["learn", "--synthetic", "10", "--queries", "5", "--samples", "200", "--out", str(run)]
    assert main(learn) == 0
    w = json.loads((run / "weights.json").read_text())
    for n in (3, 5):
        p = run / "checkpoints" / f"belief-{n:05d}.npz"
        with np.load(p) as z:
            bad = {"samples": z["samples"][:, :3], "inv_mass": np.eye(4), "n_data": np.int64(9)}[which]
        _reshaped(p, **{which: bad})
    rc, out = _check(run, capsys)
    assert rc == 1 and "belief-00003.npz cannot be trusted" in out and "belief-00005.npz cannot be trusted" in out
    assert main(learn[:-2] + ["--resume", "--out", str(run)]) == 0  # recomputed from the logs, not trusted
    assert "Traceback" not in capsys.readouterr().err
    assert json.loads((run / "weights.json").read_text()) == w
    assert main(["check", str(run), "--repair"]) == 0
    assert not (run / "checkpoints" / "belief-00003.npz").exists()
    assert _check(run, capsys)[0] == 0
    s = PreferenceSession.open(run)
    np.testing.assert_array_equal(s.estimate().mean, w["w_scaled"])


def test_a_checkpoint_without_the_inferred_person_models_arrays_does_not_fit():
    from prefnav.store import belief_misfit

    s = PreferenceSession.in_memory(synthetic_set(8, 6, np.random.default_rng(0)),
                                    SessionConfig(person_model="inferred", **FAST))
    like = s.belief
    assert belief_misfit(like, 0, like) is None
    assert "betas is missing" in belief_misfit(like._replace(betas=None), 0, like)
    assert "z has shape (200, 6)" in belief_misfit(like._replace(z=like.z[:, :6]), 0, like)
    assert "finite" in belief_misfit(like._replace(samples=np.full_like(like.samples, np.nan)), 0, like)


# --------------------------------------------------------------------------------------------- fuzzing the replay
def _fuzz_base(path):
    """A small study that holds every kind of record: answers, a skip, an undo, a continue, a finish, a growth of
    the pool, weights.json."""
    ts = synthetic_set(8, 6, np.random.default_rng(0))
    s = PreferenceSession.create(path, ts, SessionConfig(n_queries=5, stop_at=0.3, **FAST))
    _answer(s, 1)
    s.skip(s.ask().id)
    s.undo()
    while not s.done:
        _answer(s, 1)
    if s.can_continue:
        s.go_on()
        _answer(s, 1)
        if s.can_finish:
            s.finish()
    s.grow(synthetic_set(2, 6, np.random.default_rng(1)), budget=s.n_answered + 2, min_answers=1)
    _answer(s, 1)
    s.write_weights()
    s.close()
    kinds = {r["type"] for r in _records(path / "answers.jsonl")}
    assert kinds >= {"answer", "skip", "undo", "continue", "finish"}, kinds
    return path


def _edit(path, rng):
    """One seeded random edit of the file at path: flip a byte, delete / duplicate / swap lines, change a number in
    a JSON field, or truncate. Returns what was done."""
    raw = path.read_bytes()
    kinds = ["flip", "truncate"] + (["delete", "duplicate", "swap", "number", "number"] if path.suffix == ".jsonl"
                                    else [])
    kind = kinds[rng.integers(len(kinds))]
    lines = raw.splitlines(keepends=True)
    if kind == "flip":
        i = int(rng.integers(len(raw)))
        path.write_bytes(raw[:i] + bytes([raw[i] ^ int(rng.integers(1, 256))]) + raw[i + 1:])
        return f"flip byte {i}"
    if kind == "truncate":
        n = int(rng.integers(len(raw)))
        path.write_bytes(raw[:n])
        return f"truncate to {n}"
    i = int(rng.integers(len(lines)))
    if kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = min(i + 1, len(lines) - 1) if i < len(lines) - 1 else i - 1
        lines[i], lines[j] = lines[j], lines[i]
    else:
        rec = json.loads(lines[i])
        keys = [k for k, v in rec.items() if isinstance(v, int | float) and not isinstance(v, bool)]
        if not keys:
            return "nothing"
        k = keys[rng.integers(len(keys))]
        v = rec[k]
        rec[k] = [v + 1, v - 1, 0, -v, 3 * v, 999, -5, v + 0.5][rng.integers(8)]
        lines[i] = (json.dumps(rec) + "\n").encode()
        kind = f"number {k}={rec[k]} (was {v})"
    path.write_bytes(b"".join(lines))
    return f"{kind} at line {i}"


NAMES = ("queries.jsonl", "answers.jsonl", "pool.jsonl", "trajectories.npz", "round-001.npz", "config.json")


def _fuzz(tmp_path, n_edits, seed):
    """n_edits seeded single edits of every log and npz of a small study: each is refused on open (a one-line
    RunFolderError naming the file), or `check` finds the study clean, or only derived files wrong (which --repair
    rebuilds, never touching an answer, leaving it clean); and then its estimate equals a replay of its records from
    scratch (no checkpoint)."""
    import shutil

    from prefnav import folder_check as check

    base = _fuzz_base(tmp_path / "base")
    files = sorted(p.relative_to(base) for p in base.rglob("*") if p.is_file() and p.suffix in (".jsonl", ".npz"))
    rng = np.random.default_rng(seed)
    scratch: dict[str, np.ndarray] = {}
    outcomes = {"refused": 0, "repaired": 0, "clean": 0}
    for k in range(n_edits):
        run = tmp_path / f"e{k}"
        shutil.copytree(base, run)
        name = files[k % len(files)]
        what = f"{name}: {_edit(run / name, rng)}"
        try:
            found, _, _ = check.problems(run)
        except RunFolderError as exc:
            msg = str(exc)
            assert "\n" not in msg and any(n in msg for n in NAMES), (what, msg)
            outcomes["refused"] += 1
            shutil.rmtree(run)
            continue
        logs = {n: (run / n).read_bytes() for n in ("queries.jsonl", "answers.jsonl", "pool.jsonl")}
        if found:
            check.repair(run)
            for n, before in logs.items():  # a torn tail dropped, nothing else
                assert before.startswith((run / n).read_bytes()), what
            found, _, _ = check.problems(run)
            assert not found, (what, found)
            outcomes["repaired"] += 1
        else:
            outcomes["clean"] += 1
        session, _ = PreferenceSession.inspect(run)
        key = json.dumps([[{k: v for k, v in r.items() if k != "time"} for r in _records(run / n)]
                          for n in logs if (run / n).is_file()])
        if key not in scratch:
            bare = tmp_path / "bare"
            shutil.copytree(run, bare)
            shutil.rmtree(bare / "checkpoints", ignore_errors=True)
            scratch[key] = PreferenceSession.inspect(bare)[0].estimate().mean
            shutil.rmtree(bare)
        np.testing.assert_allclose(session.estimate().mean, scratch[key], rtol=0, atol=1e-12, err_msg=what)
        shutil.rmtree(run)
    assert sum(outcomes.values()) == n_edits
    return outcomes


def test_fifty_random_edits_are_refused_or_give_a_study_that_checks_clean(tmp_path):
    outcomes = _fuzz(tmp_path, 50, seed=1)
    assert outcomes["refused"] > 10 and outcomes["clean"] + outcomes["repaired"] > 5, outcomes


@pytest.mark.slow
def test_a_thousand_random_edits_are_refused_or_give_a_study_that_checks_clean(tmp_path):
    outcomes = _fuzz(tmp_path, 1000, seed=2)
    assert outcomes["refused"] > 200 and outcomes["clean"] + outcomes["repaired"] > 100, outcomes
