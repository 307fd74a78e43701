"""prefnav.weights_file: weights.json's builder, writer and checking reader, and RL's reward weights from it."""

import json

import numpy as np
import pytest

from prefnav import set_meta
from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS, PERSONAS_RAW
from prefnav.named_weights import PRESETS
from prefnav.weights_file import (
    FIELDS,
    OPTIONAL_FIELDS,
    SCHEMA_VERSION,
    RewardWeights,
    WeightsFileError,
    load_weights,
    read_weights_json,
    weights_json,
    write_weights_json,
)


def _write(tmp_path, **fields):
    data = {"feature_names": list(FEATURE_NAMES), "w_scaled": [0.1] * 6, "w_raw": [0.5, 1, 2, 3, 4, 5],
            "scale": [1] * 6, **fields}
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(data))
    return path


# ------------------------------------------------------------------------------------ the study's record


def _builder_args(session):
    """weights_json's arguments for a session, from its public facts (what PreferenceSession.weights_json passes)."""
    est = session.estimate()
    return est, {
        "scale": session.scaling.scale,
        "scaling": session.config.scaling if session.config.scale_features else "none",
        "n_skipped": session.n_skipped, "n_trajectories": session.trajset.n,
        "pool_rounds": len(session.pool_rounds), "complete": session.done,
        "continued_past_target": session.continued, "stopped_because": session.stopped_because,
        "stop_at": session.config.stop_at,
        "reference_features": [n for n, k in zip(est.names, session.gauge.keep, strict=True) if not k],
        "human_seconds": session.human_seconds(),
        "wrong_sign_means": set_meta.wrong_sign_means(session.trajset.meta, est.names),
        "belief": session.config.belief, "optimizer": session.optimizer, "beta": session.config.beta,
        "diagnostics": session.belief.diagnostics._asdict()}


@pytest.fixture(scope="module")
def session():
    """A finished in-memory study on a synthetic set whose endings are one-hot (so it has a reference feature),
    with one query skipped."""
    from prefnav import PreferenceSession, SessionConfig, SoftmaxUser, run_simulated, synthetic_set

    ts = synthetic_set(12, 6, np.random.default_rng(0))
    ts.phi[:, :4] = np.eye(4)[np.arange(12) % 4]  # every drive has exactly one ending
    s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=4, n_samples=200, seed=2, person_model="fixed"))
    s.skip(s.ask().id)
    run_simulated(s, SoftmaxUser(np.array([0.5, -0.5, -0.2, -0.3, 0.5, 0.2])), seed=1)
    assert s.done and s.n_skipped == 1 and not s.gauge.trivial
    return s


def test_the_builder_gives_the_sessions_record_with_its_version_first(session):
    est, facts = _builder_args(session)
    built = weights_json(est, **facts)
    assert list(built) == list(session.weights_json()) == [f for f in FIELDS if f not in OPTIONAL_FIELDS]  # in order
    assert list(built)[0] == "schema_version" and built["schema_version"] == SCHEMA_VERSION
    assert json.dumps(built) == json.dumps(session.weights_json())  # values (NaN too), order
    assert None in built["sign_probability"] and built["reference_features"]  # the reference feature's


def test_a_written_record_reads_back_field_for_field(session, tmp_path):
    path = write_weights_json(tmp_path / "w" / "weights.json", session.weights_json())
    on_disk = json.loads(path.read_text())
    assert on_disk["schema_version"] == SCHEMA_VERSION  # the writer adds the version to a record without one
    assert on_disk == json.loads(json.dumps(session.weights_json()))
    rec = read_weights_json(path)
    assert rec.schema_version == SCHEMA_VERSION and rec.feature_names == FEATURE_NAMES
    assert list(rec.w_raw) == on_disk["w_raw"] and rec.n_answers == session.n_answered and rec.complete
    assert rec.verdict.lines == on_disk["verdict"]["lines"] and rec.diagnostics == on_disk["diagnostics"]
    assert list(rec.sign_probability) == on_disk["sign_probability"] and rec.n_skipped == 1
    assert not any(tmp_path.rglob(".*.tmp-*"))  # atomic: no temporary left
    assert load_weights(path, feature_names=FEATURE_NAMES).w_raw == tuple(on_disk["w_raw"])  # RL reads the same


def test_a_file_from_before_the_version_still_reads(session, tmp_path):
    today = {k: v for k, v in session.weights_json().items() if k != "schema_version"}  # as before the version
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(today))
    assert read_weights_json(path).schema_version == 0
    first = {k: today[k] for k in ("feature_names", "w_scaled", "w_scaled_std", "w_raw", "scale", "n_answers",
                                   "complete", "belief", "optimizer", "beta", "diagnostics", "note")}
    path.write_text(json.dumps(first))  # the first weights.json's fields only
    rec = read_weights_json(path)
    assert rec.verdict is None and rec.n_trajectories is None and rec.w_raw == tuple(today["w_raw"])


def _damage(record, change):
    record = json.loads(json.dumps(record))
    change(record)
    return record


DAMAGE = [
    (lambda r: r.pop("n_answers"), "no 'n_answers' field"),
    (lambda r: r.pop("verdict"), "no 'verdict' field"),  # a version-1 record has every field
    (lambda r: r.update(n_answers="4"), "n_answers must be a whole number >= 0, got '4'"),
    (lambda r: r.update(n_answers=True), "n_answers must be a whole number"),
    (lambda r: r.update(complete="yes"), "complete must be true or false"),
    (lambda r: r.update(feature_names="success"), "feature_names must be a list of distinct"),
    (lambda r: r.update(feature_names=["a"] * 6), "feature_names must be a list of distinct"),
    (lambda r: r.update(w_raw=[1.0, 2.0]), "w_raw must be a list of 6 finite numbers"),
    (lambda r: r.update(w_scaled=[0.1] * 5 + ["x"]), "w_scaled must be a list of 6 finite numbers"),
    (lambda r: r.update(scale=[1.0] * 5 + [0.0]), "scale must be a list of 6 finite positive numbers"),
    (lambda r: r.update(sign_probability=[0.5] * 7), "sign_probability must be a list of 6 probabilities"),
    (lambda r: r.update(implied_sign_probability=[1.5] * 6), "implied_sign_probability must be a list of 6"),
    (lambda r: r.update(reference_features=["nope"]), "reference_features must be a list of names"),
    (lambda r: r.update(scaling="log"), "scaling must be one of std, terminal_max_std, none"),
    (lambda r: r.update(stop_at="0.9"), "stop_at must be a finite number or null"),
    (lambda r: r.update(stopped_because=3), "stopped_because must be a non-empty string or null"),
    (lambda r: r["verdict"].update(lines="fine"), "verdict must be an object"),
    (lambda r: r["verdict"].pop("trustworthy"), "verdict must be an object"),
    (lambda r: r["diagnostics"].pop("ess"), "diagnostics must be an object"),
    (lambda r: r["human_seconds_detail"].pop("total_s"), "human_seconds_detail must be an object"),
    (lambda r: r.update(human_seconds=-1), "human_seconds must be a number of seconds >= 0"),
    (lambda r: r.update(belief=""), "belief must be a non-empty string"),
    (lambda r: r.update(schema_version=SCHEMA_VERSION + 1), "schema_version must be a whole number from 0"),
]


@pytest.mark.parametrize("change, match", DAMAGE)
def test_the_reader_refuses_a_damaged_record_naming_the_file_and_field(session, tmp_path, change, match):
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(_damage({"schema_version": SCHEMA_VERSION, **session.weights_json()}, change)))
    with pytest.raises(WeightsFileError) as info:
        read_weights_json(path)
    msg = str(info.value)
    assert match in msg and msg.startswith(f"{path}: ") and "\n" not in msg
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("text, match", [
    ("{", "not JSON"), ("", "not JSON"), ("[1, 2]", "expected a JSON object"), ("null", "expected a JSON object")])
def test_the_reader_refuses_what_is_not_a_record(tmp_path, text, match):
    path = tmp_path / "weights.json"
    path.write_text(text)
    with pytest.raises(WeightsFileError, match=match) as info:
        read_weights_json(path)
    assert str(info.value).startswith(f"{path}: ")


def test_the_reader_refuses_a_missing_or_undecodable_file(tmp_path):
    with pytest.raises(WeightsFileError, match="cannot be read"):
        read_weights_json(tmp_path / "nope.json")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe{")
    with pytest.raises(WeightsFileError, match="cannot be read"):
        read_weights_json(tmp_path / "bin.json")


def test_the_writer_refuses_a_bad_record_and_writes_nothing(session, tmp_path):
    path = tmp_path / "weights.json"
    with pytest.raises(WeightsFileError, match="w_raw must be"):
        write_weights_json(path, {**session.weights_json(), "w_raw": [1.0]})
    with pytest.raises(WeightsFileError, match="only schema_version 1 is written"):
        write_weights_json(path, {**session.weights_json(), "schema_version": 0})
    assert not any(tmp_path.iterdir())


# ------------------------------------------------------------------------------------ RL's reward weights


def test_presets_are_the_one_registry():
    np.testing.assert_array_equal(load_weights("hand").array, HAND_DESIGNED_WEIGHTS)
    np.testing.assert_array_equal(load_weights("paper").array, PAPER_LEARNED_WEIGHTS)
    for name, w in PERSONAS_RAW.items():  # `prefnav train --weights navigator` and `learn --true-weights navigator`
        got = load_weights(name, feature_names=FEATURE_NAMES)
        np.testing.assert_array_equal(got.array, w)
        assert got.feature_names == FEATURE_NAMES and PRESETS[name].units == "raw"
    hw = load_weights("highway")
    assert hw.feature_names == ("collision_reward", "right_lane_reward", "high_speed_reward", "on_road_reward")
    np.testing.assert_allclose(hw.array, [-2 / 3, 1 / 15, 4 / 15, 2 / 3])


def test_file_uses_w_raw(tmp_path):
    w = load_weights(_write(tmp_path))
    np.testing.assert_array_equal(w.array, [0.5, 1, 2, 3, 4, 5])
    assert w.source.endswith("weights.json") and w.feature_names == FEATURE_NAMES


def test_weights_are_matched_by_name_not_position(tmp_path):
    path = _write(tmp_path, feature_names=list(FEATURE_NAMES)[::-1])
    w = load_weights(path)
    assert w.feature_names == FEATURE_NAMES[::-1]
    np.testing.assert_array_equal(load_weights(path, feature_names=FEATURE_NAMES).array, [5, 4, 3, 2, 1, 0.5])
    four = _write(tmp_path, feature_names=["a", "b", "c", "d"], w_raw=[1, 2, 3, 4])
    assert load_weights(four, feature_names=("d", "c", "b", "a")).w_raw == (4.0, 3.0, 2.0, 1.0)
    with pytest.raises(ValueError, match=r"missing \['e'\]; extra \['a'\]"):
        load_weights(four, feature_names=("b", "c", "d", "e"))
    with pytest.raises(ValueError, match=r"missing \['success', .*extra \['a', 'b', 'c', 'd'\]"):
        load_weights(four, feature_names=FEATURE_NAMES)


@pytest.mark.parametrize("fields, match", [
    ({"feature_names": ["a"] * 6}, "twice"),
    ({"feature_names": "success"}, "feature_names"),
    ({"w_raw": [1, 2, 3]}, "3 weights for the 6 features"),
    ({"w_raw": [1, 2, 3, 4, 5, float("nan")]}, "finite"),
    ({"w_raw": [0] * 6}, "all zero"),
    ({"w_raw": ["x"] * 6}, "numbers"),
    ({"complete": False}, "not complete"),
])
def test_bad_files(tmp_path, fields, match):
    with pytest.raises(ValueError, match=match):
        load_weights(_write(tmp_path, **fields))


def test_incomplete_allowed_on_request(tmp_path):
    assert load_weights(_write(tmp_path, complete=False), allow_incomplete=True).w_raw[0] == 0.5


def test_missing_and_not_json(tmp_path):
    with pytest.raises(ValueError, match="neither a preset"):
        load_weights(tmp_path / "nope.json")
    with pytest.raises(ValueError, match="env's own reward"):
        load_weights("default")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(ValueError, match="not JSON"):
        load_weights(bad)
    no_raw = tmp_path / "noraw.json"
    no_raw.write_text(json.dumps({"feature_names": list(FEATURE_NAMES)}))
    with pytest.raises(ValueError, match="w_raw"):
        load_weights(no_raw)


def test_reward_weights_value():
    w = RewardWeights((1.0, -2.0), "x", ("a", "b"))
    assert w.to_json() == {"feature_names": ["a", "b"], "w_raw": [1.0, -2.0], "source": "x"}
    assert RewardWeights(tuple(HAND_DESIGNED_WEIGHTS), source="config.json").feature_names == FEATURE_NAMES
    with pytest.raises(ValueError, match="2 weights for the 3 features"):
        RewardWeights((1.0, 2.0), "x", ("a", "b", "c"))


def test_the_core_module_imports_no_rl_sim_web_or_torch():
    import subprocess
    import sys

    code = ("import sys, prefnav.weights_file; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'fastapi', 'uvicorn', 'jax') "
            "or m.startswith(('prefnav.rl', 'prefnav.sim', 'prefnav.ui'))]; assert not bad, bad")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


# ------------------------------------------------------------------------------------ the inferred person model


@pytest.fixture(scope="module")
def inferred_record():
    from prefnav import PreferenceSession, SessionConfig, SoftmaxUser, run_simulated, synthetic_set

    ts = synthetic_set(12, 4, np.random.default_rng(0))
    s = PreferenceSession.in_memory(ts, SessionConfig(n_queries=4, n_samples=200, seed=2, person_model="inferred"))
    run_simulated(s, SoftmaxUser(np.array([0.5, -0.5, -0.2, 0.3]), beta=2.0), seed=1)
    return {"schema_version": SCHEMA_VERSION, **s.weights_json()}, s.estimate().person


def test_an_inferred_person_record_reads_back(inferred_record, tmp_path):
    record, person = inferred_record
    assert [k for k in record if k in ("beta", "person_model", "beta_90", "lapse", "lapse_90")] == [
        "beta", "person_model", "beta_90", "lapse", "lapse_90"]  # FIELDS' order
    rec = read_weights_json(write_weights_json(tmp_path / "weights.json", record))
    assert rec.person_model == "inferred" and rec.beta == pytest.approx(person.beta)
    assert rec.beta_90 == pytest.approx(person.beta_90) and rec.lapse_90 == pytest.approx(person.lapse_90)


def test_a_record_from_before_the_person_fields_reads_as_fixed(session, tmp_path):
    record = {"schema_version": SCHEMA_VERSION, **session.weights_json()}
    for k in ("person_model", "beta_90", "lapse", "lapse_90"):
        record.pop(k)
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(record))
    rec = read_weights_json(path)
    assert rec.person_model == "fixed" and rec.beta_90 is None and rec.lapse is None and rec.lapse_90 is None


@pytest.mark.parametrize("change, match", [
    (lambda r: r.update(person_model="smart"), "person_model must be one of fixed, inferred"),
    (lambda r: r.update(lapse=1.5), "lapse must be a probability or null"),
    (lambda r: r.update(beta_90=[3.0, 1.0]), "beta_90 must be [low, high]"),
    (lambda r: r.update(lapse_90=None), "person_model is inferred but lapse_90 are null or missing"),
    (lambda r: r.update(person_model="fixed"), "person_model is fixed but beta_90, lapse, lapse_90 are given"),
])
def test_the_reader_refuses_a_damaged_person_record(inferred_record, tmp_path, change, match):
    path = tmp_path / "weights.json"
    path.write_text(json.dumps(_damage(inferred_record[0], change)))
    with pytest.raises(WeightsFileError, match=match.replace("[", r"\[")):
        read_weights_json(path)
