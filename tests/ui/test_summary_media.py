"""Trajectory summaries and the media cache: what a person sees, rendered once and read back from disk."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from ui_sets import path_set

from prefnav.trajectory import TrajectorySet, synthetic_set
from prefnav.ui import media
from prefnav.ui.media import MediaCache, frame_indices
from prefnav.ui.summary import summarize


def decode(data_or_path) -> np.ndarray:
    from PIL import Image

    data = data_or_path if isinstance(data_or_path, bytes) else data_or_path.read_bytes()
    return np.asarray(Image.open(io.BytesIO(data)))


@pytest.fixture(scope="module")
def generated(town_trajset):
    """The real generator's set (its meta names the town, start and goal spawn indices)."""
    return town_trajset


def test_frame_indices():
    assert frame_indices(0).size == 0
    assert frame_indices(1).tolist() == [0]
    assert frame_indices(5).tolist() == [0, 1, 2, 3, 4]
    idx = frame_indices(1000)
    assert idx[0] == 0 and idx[-1] == 999 and len(idx) == media.MAX_FRAMES and np.all(np.diff(idx) > 0)
    assert len(frame_indices(media.MAX_FRAMES + 1)) == media.MAX_FRAMES


def test_summary_of_a_generated_set(generated):
    ts = generated
    for i in range(ts.n):
        s = summarize(ts, i, media.DefaultRenderer(ts).goal_xy(ts, i))
        assert s["reached_goal"] == (ts.outcomes[i] == "success")
        assert s["collision"] == (ts.outcomes[i] == "collision")
        assert s["time_s"] == pytest.approx(ts.length(i) * 0.1)
        speed = ts.states[ts.steps(i), ts.meta["state_names"].index("speed_kmh")]
        assert s["mean_speed_kmh"] == pytest.approx(float(np.mean(speed)), abs=0.06)
        dist = ts.states[ts.steps(i), ts.meta["state_names"].index("dist_to_goal_m")]
        assert s["closest_to_goal_m"] == pytest.approx(float(dist.min()), abs=0.01)
        assert s["sentences"] and set(s["features"]) == set(ts.feature_names)


def test_summary_without_steps_uses_the_features():
    ts = synthetic_set(4, 6, np.random.default_rng(0))
    s = summarize(ts, 0)
    assert s["time_s"] is None and s["mean_speed_kmh"] is None and s["closest_to_goal_m"] is None
    assert s["reached_goal"] == (ts.phi[0, 0] > 0) and s["collision"] == (ts.phi[0, 1] < 0)


def test_summary_from_positions_and_a_goal_point():
    ts = path_set(3, steps=40)
    s = summarize(ts, 1)
    st = ts.states[ts.steps(1)]
    gx, gy = ts.meta["goals"][1]
    closest = float(np.hypot(st[:, 0] - gx, st[:, 1] - gy).min())
    assert s["closest_to_goal_m"] == pytest.approx(closest, abs=0.01)
    assert s["mean_speed_kmh"] == pytest.approx(float(st[:, 3].mean() * 3.6), abs=0.06)


def test_town_media_rendered_once_and_read_back(generated, tmp_path):
    calls = []

    def counting(ts, i):
        calls.append(i)
        return renderer(ts, i)

    renderer = media.DefaultRenderer(generated)
    cache = MediaCache(generated, tmp_path, counting)
    m = cache.manifest(0)
    assert set(m["views"]) == {"topdown", "camera"}
    n = min(generated.length(0), media.TOPDOWN_MAX_FRAMES)
    assert m["views"]["camera"]["n"] == min(generated.length(0), media.MAX_FRAMES)
    assert m["duration_s"] == pytest.approx(generated.length(0) * 0.1)
    top = decode(cache.file(0, "topdown.png"))
    v = m["views"]["topdown"]
    assert top.shape[1] == v["cols"] * v["w"] and top.shape[0] == -(-n // v["cols"]) * v["h"]
    assert decode(cache.file(0, "camera.jpg")).shape[1] == m["views"]["camera"]["cols"] * 128
    cache.manifest(0)
    again = MediaCache(generated, tmp_path, counting)  # a restarted server reads the cache
    assert again.manifest(0) == m and calls == [0]
    assert cache.file(0, "../manifest.json") is None and cache.file(99, "topdown.png") is None


def test_media_of_another_set_is_not_reused(tmp_path):
    a, b = path_set(3, seed=0), path_set(3, seed=1)
    MediaCache(a, tmp_path).manifest(0)
    calls = []
    MediaCache(b, tmp_path, lambda ts, i: calls.append(i) or media.path_frames(ts, i)).manifest(0)
    assert calls == [0]
    assert json.loads((tmp_path / "0000" / "manifest.json").read_text())["fingerprint"] == b.fingerprint()


def test_resimulated_frames_when_only_actions_are_stored(generated):
    ts = generated
    bare = TrajectorySet(phi=ts.phi, kinds=ts.kinds, outcomes=ts.outcomes, offsets=ts.offsets,
                         actions=ts.actions, meta={k: v for k, v in ts.meta.items() if k != "state_names"})
    top, cam = media.DefaultRenderer(bare)(bare, 1)
    assert len(top) == len(cam) == min(ts.length(1) + 1, media.MAX_FRAMES)  # frame 0 is the start pose
    m = MediaCache(bare, None).manifest(1)
    assert m["views"]["topdown"]["n"] == min(ts.length(1) + 1, media.TOPDOWN_MAX_FRAMES)


def test_bare_paths_and_features_only(tmp_path):
    ts = path_set(2)
    m = MediaCache(ts, None).manifest(0)
    assert set(m["views"]) == {"topdown"} and m["views"]["topdown"]["w"] == media.PATH_VIEW_PX
    assert MediaCache(synthetic_set(3, 6, np.random.default_rng(0)), tmp_path).manifest(1)["views"] == {}


def test_a_failing_renderer_leaves_features_only(tmp_path, caplog):
    def broken(ts, i):
        raise RuntimeError("boom")

    m = MediaCache(path_set(2), tmp_path, broken).manifest(0)
    assert m["views"] == {} and "boom" in caplog.text


def test_crawl_intervals_follow_the_time_model(generated, tmp_path):
    from prefnav.querying.human_time import TimeModel, crawl_intervals_s, crawl_masks
    from prefnav.states import step_dt

    cache = MediaCache(generated, tmp_path)
    masks = crawl_masks(generated, TimeModel())
    for i in range(generated.n):
        m = cache.manifest(i)
        assert m["version"] == media.MEDIA_VERSION and m["crawl_speed_kmh"] == TimeModel().crawl_speed_kmh
        assert m["crawl_s"] == crawl_intervals_s(masks[i], step_dt(generated))
        assert all(0 <= t0 < t1 <= m["duration_s"] + 1e-9 for t0, t1 in m["crawl_s"])
    assert any(m["crawl_s"] for m in map(cache.manifest, range(generated.n)))  # drives start from rest


def test_crawl_speed_and_version_changes_rerender(tmp_path):
    from ui_sets import speed_set

    from prefnav.querying.human_time import TimeModel

    ts = speed_set([np.r_[np.zeros(5), np.full(10, 1.0), np.full(10, 8.0)], np.full(20, 8.0)])
    assert MediaCache(ts, tmp_path).manifest(0)["crawl_s"] == [[0.0, 1.5]]  # 1 m/s = 3.6 km/h crawls
    calls = []
    slow = MediaCache(ts, tmp_path, lambda t, i: calls.append(i) or media.path_frames(t, i),
                      time_model=TimeModel(crawl_speed_kmh=1.0))
    assert slow.manifest(0)["crawl_s"] == [[0.0, 0.5]] and calls == [0]
    path = tmp_path / "0000" / "manifest.json"
    old = {**json.loads(path.read_text()), "version": media.MEDIA_VERSION - 1}
    path.write_text(json.dumps(old))
    assert MediaCache(ts, tmp_path, lambda t, i: calls.append(i) or media.path_frames(t, i),
                      time_model=TimeModel(crawl_speed_kmh=1.0)).manifest(0)["version"] == media.MEDIA_VERSION
    assert calls == [0, 0]
    assert MediaCache(synthetic_set(3, 6, np.random.default_rng(0)), None).manifest(0)["crawl_s"] == []
