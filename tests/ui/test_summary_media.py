"""Trajectory summaries and the media cache: what a person sees, rendered once and read back from disk."""

from __future__ import annotations

import io
import json
from pathlib import Path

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
    gx, gy = ts.meta["goal_xy"][1]
    closest = float(np.hypot(st[:, 0] - gx, st[:, 1] - gy).min())
    assert s["closest_to_goal_m"] == pytest.approx(closest, abs=0.01)
    assert s["mean_speed_kmh"] == pytest.approx(float(st[:, 3].mean()), abs=0.06)


def test_town_media_rendered_once_and_read_back(generated, tmp_path):
    calls = []

    def counting(ts, i):
        calls.append(i)
        return renderer(ts, i)

    renderer = media.DefaultRenderer(generated, topdown=False)  # as the cache renders: the page draws the top-down
    cache = MediaCache(generated, tmp_path, counting)
    m = cache.manifest(0)
    assert set(m["views"]) == {"camera"} and len(m["track"]["t_s"]) == generated.length(0)
    assert m["views"]["camera"]["n"] == min(generated.length(0), media.MAX_FRAMES)
    assert m["duration_s"] == pytest.approx(generated.length(0) * 0.1)
    assert decode(cache.file(0, "camera.jpg")).shape[1] == m["views"]["camera"]["cols"] * 128
    assert cache.file(0, "topdown.png") is None
    cache.manifest(0)
    again = MediaCache(generated, tmp_path, counting)  # a restarted server reads the cache
    assert again.manifest(0) == m and calls == [0]
    assert cache.file(0, "../manifest.json") is None and cache.file(99, "topdown.png") is None


def test_whole_town_top_down_frames_on_request(generated):
    """DefaultRenderer(ts) still renders the top-down sprite frames (the cache asks for camera frames only)."""
    top, cam = media.DefaultRenderer(generated)(generated, 0)
    n = min(generated.length(0), media.MAX_FRAMES)
    assert top.shape == (n, *top.shape[1:]) and top.shape[2] == media.TOPDOWN_PX and cam.shape == (n, 128, 128, 3)


def test_track_start_goal_bounds_and_ending_in_the_manifest(generated):
    ts = generated
    cache = MediaCache(ts, None)
    names = ts.meta["state_names"]
    spawn = cache.scene().town.spawn
    for i in range(ts.n):
        m = cache.manifest(i)
        st = ts.states[ts.steps(i)].astype(np.float64)
        tr = m["track"]
        n = ts.length(i)
        assert set(tr) == {"t_s", "x_m", "y_m", "yaw_rad", "speed_kmh"} and all(len(v) == n for v in tr.values())
        assert tr["t_s"] == pytest.approx(np.arange(n) * 0.1)  # 10 poses per simulated second
        assert tr["x_m"] == pytest.approx(st[:, names.index("x_m")], abs=0.006)
        assert tr["y_m"] == pytest.approx(st[:, names.index("y_m")], abs=0.006)
        assert tr["speed_kmh"] == pytest.approx(st[:, names.index("speed_kmh")], abs=0.06)
        yaw = np.array(tr["yaw_rad"])
        assert np.abs(np.angle(np.exp(1j * (yaw - st[:, names.index("yaw_rad")])))).max() < 0.002
        assert np.abs(np.diff(yaw)).max() < np.pi  # unwrapped: interpolation turns the short way
        assert m["start_m"] == pytest.approx(spawn[ts.meta["start"][i], :2], abs=0.006)
        assert m["goal_m"] == pytest.approx(spawn[ts.meta["goal"][i], :2], abs=0.006)
        e = m["ending"]
        assert e["kind"] == ts.outcomes[i] and e["t_s"] == pytest.approx(m["duration_s"])
        assert (e["x_m"], e["y_m"]) == pytest.approx(tuple(st[-1, :2]), abs=0.006)
        x0, y0, x1, y1 = m["bounds_m"]
        pts = np.vstack([st[:, :2], [m["start_m"]], [m["goal_m"]]])
        assert (x0, y0) == pytest.approx(tuple(pts.min(axis=0)), abs=0.006)
        assert (x1, y1) == pytest.approx(tuple(pts.max(axis=0)), abs=0.006)
    assert {cache.manifest(i)["ending"]["kind"] for i in range(ts.n)} >= {"success", "collision", "long_time"}


def test_track_heading_from_the_motion_when_there_is_no_yaw():
    ts = path_set(2, steps=40)
    st = ts.states.copy()
    st[ts.steps(0).start + 10 : ts.steps(0).start + 20, :2] = st[ts.steps(0).start + 10, :2]  # stands for 1 s
    no_yaw = TrajectorySet(phi=ts.phi, offsets=ts.offsets, states=st[:, [0, 1, 3]], outcomes=ts.outcomes,
                           meta={**ts.meta, "state_names": ["x_m", "y_m", "speed_kmh"]})
    yaw = np.array(MediaCache(no_yaw, None).manifest(0)["track"]["yaw_rad"])
    true = st[ts.steps(0), 2]
    moving = np.r_[0:10, 20:39]
    assert np.abs(yaw[moving] - true[moving]).max() < 0.05  # toward the next position
    assert np.all(yaw[10:19] == yaw[9])  # held while standing still (19 -> 20 moves again)
    assert np.all(media.heading_from_motion(np.zeros((5, 2)), yaw0=1.0) == 1.0)


def test_track_keeps_ten_poses_per_second_of_fine_steps():
    from ui_sets import speed_set

    ts = speed_set([np.full(101, 8.0), np.full(50, 8.0)], dt=0.02)
    tr = MediaCache(ts, None).manifest(0)["track"]
    assert tr["t_s"] == pytest.approx(np.arange(0, 101, 5) * 0.02)  # every 5th step, the last one kept
    assert np.diff(tr["t_s"]).max() <= 0.1 + 1e-9 and tr["x_m"][-1] == pytest.approx(float(ts.states[100, 0]), abs=0.01)


def test_town_background_and_how_its_pixels_map_to_metres(generated, tmp_path):
    cache = MediaCache(generated, tmp_path)
    info = cache.town_info()
    town = cache.scene().town
    ppm = info["px_per_m"]
    assert ppm >= 4 and info["url"].startswith("media/town.png")
    f = cache.town_file()
    assert isinstance(f, Path) and f.parent == tmp_path
    img = decode(f)
    assert img.shape == (info["height_px"], info["width_px"], 3)
    assert info["extent_m"] == pytest.approx([info["width_px"] / ppm, info["height_px"] / ppm])
    assert info["extent_m"] == pytest.approx([town.color.shape[1] * town.mpp, town.color.shape[0] * town.mpp])
    ey = info["extent_m"][1]
    for x, y, _ in town.spawn[::7]:  # a spawn point's pixel is the town raster's cell there (a road)
        px, py = int(x * ppm), int((ey - y) * ppm)
        assert tuple(img[py, px]) == tuple(town.color[int(y / town.mpp), int(x / town.mpp), :3])
    mtime = f.stat().st_mtime_ns
    assert MediaCache(generated, tmp_path).town_file() == f and f.stat().st_mtime_ns == mtime  # rendered once
    in_memory = MediaCache(generated, None)
    data = in_memory.town_file()
    assert isinstance(data, bytes) and decode(data).shape == img.shape and in_memory.town_file() is data
    assert MediaCache(path_set(2), tmp_path).town_info() is None and MediaCache(path_set(2), None).town_file() is None


def test_media_of_another_set_is_not_reused(tmp_path):
    a, b = path_set(3, seed=0), path_set(3, seed=1)
    MediaCache(a, tmp_path).manifest(0)
    calls = []
    MediaCache(b, tmp_path, lambda ts, i: calls.append(i) or media.path_frames(ts, i)).manifest(0)
    assert calls == [0]
    assert json.loads((tmp_path / "0000" / "manifest.json").read_text())["fingerprint"] == media.drive_fingerprint(b, 0)


def test_a_grown_pool_keeps_the_media_of_its_earlier_drives(tmp_path):
    a, b = path_set(3, seed=0), path_set(2, seed=1)
    MediaCache(a, tmp_path).manifest(1)
    calls = []
    grown = MediaCache(a.concat(b), tmp_path, lambda ts, i: calls.append(i) or media.path_frames(ts, i))
    grown.manifest(1)
    grown.manifest(3)  # a new drive is rendered, the earlier one is read back
    assert calls == [3]


def test_resimulated_frames_when_only_actions_are_stored(generated):
    ts = generated
    bare = TrajectorySet(phi=ts.phi, kinds=ts.kinds, outcomes=ts.outcomes, offsets=ts.offsets,
                         actions=ts.actions, meta={k: v for k, v in ts.meta.items() if k != "state_names"})
    top, cam = media.DefaultRenderer(bare)(bare, 1)
    assert len(top) == len(cam) == min(ts.length(1) + 1, media.MAX_FRAMES)  # frame 0 is the start pose
    m = MediaCache(bare, None).manifest(1)
    assert set(m["views"]) == {"camera"} and m["views"]["camera"]["n"] == min(ts.length(1) + 1, media.MAX_FRAMES)
    tr = m["track"]  # re-simulated: the stored drive, after its start pose
    assert len(tr["t_s"]) == ts.length(1) + 1 and tr["t_s"][-1] == pytest.approx(m["duration_s"])
    assert tr["x_m"][1:] == pytest.approx(ts.states[ts.steps(1), 0].astype(float), abs=0.02)
    assert tr["y_m"][1:] == pytest.approx(ts.states[ts.steps(1), 1].astype(float), abs=0.02)
    assert m["ending"]["kind"] == ts.outcomes[1]


def test_bare_paths_and_features_only(tmp_path):
    ts = path_set(2)
    m = MediaCache(ts, None).manifest(0)
    assert m["views"] == {} and len(m["track"]["x_m"]) == 40 and m["duration_s"] == pytest.approx(4.0)
    assert m["goal_m"] == pytest.approx(ts.meta["goal_xy"][0], abs=0.006) and m["ending"]["kind"] == "timeout"
    assert m["start_m"] == pytest.approx(ts.states[0, :2].astype(float), abs=0.006)  # no start: where it began
    top, cam = media.DefaultRenderer(ts)(ts, 0)  # the sprite frames of the bare path, when asked for
    assert cam is None and top.shape[1:] == (media.PATH_VIEW_PX, media.PATH_VIEW_PX, 3)
    feats = MediaCache(synthetic_set(3, 6, np.random.default_rng(0)), tmp_path).manifest(1)
    assert feats["views"] == {} and "track" not in feats and "duration_s" not in feats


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
