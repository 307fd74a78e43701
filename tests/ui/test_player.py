"""The clip player in headless Chromium: the zoomed top-down view drawn from each drive's track, the car arrow,
playback frame rate, end labels, pause, per-drive replay and the fast-forward indicator (static/player.js)."""

from __future__ import annotations

import re
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from browsing import CHROMIUM
from player_sets import ending_set, subset
from ui_sets import make_session, path_set, speed_set

from prefnav.session import PreferenceSession
from prefnav.trajectory import synthetic_set
from prefnav.ui.app import start_server

COLOR = {"a": (37, 99, 235), "b": (194, 65, 12)}  # #2563eb, #c2410c
MOVING, STILL, CRAWL = 8.0, 0.0, 1.0  # m/s: 29 km/h; standing; 3.6 km/h (below the 5 km/h crawl speed)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)"),
]


@pytest.fixture(scope="module")
def local_town(town_trajset, tmp_path_factory):
    """The generator's designed drives (one start, one goal: a small area of the town) and their media."""
    from prefnav.ui.media import MediaCache

    ts = subset(town_trajset, [0, 1, 2, 3, 4, 5])
    folder = tmp_path_factory.mktemp("town-media")
    cache = MediaCache(ts, folder)
    for i in range(ts.n):
        cache.manifest(i)
    cache.town_file()
    return ts, folder


@contextmanager
def page_on(browser, run_dir: Path, ts, media: Path | None = None, width: int = 1360):
    """Serve a one-query study of ts in run_dir and open its page; yields (page, errors)."""
    make_session(run_dir, ts, n_queries=1)
    if media is not None:
        shutil.copytree(media, run_dir / "media")
    server = start_server(PreferenceSession.open(run_dir), "127.0.0.1", 0, run_dir=run_dir)
    errors: list[str] = []
    page = browser.new_page(viewport={"width": width, "height": 1000})
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto(server.url)
        page.wait_for_function("window.prefnav && window.prefnav.ready", timeout=30_000)
        yield page, errors
    finally:
        page.close()
        server.stop()


def by_side(page) -> dict[str, dict]:
    """The shown query's drives, {"a": media, "b": media}."""
    q = page.evaluate("prefnav.state.query")
    return {"a": q["trajectories"][0]["media"], "b": q["trajectories"][1]["media"]}


def panels(page) -> list[dict]:
    return page.evaluate("prefnav.player.panels.map(({side, t, ended, pose}) => ({side, t, ended, pose}))")


def next_frame(page) -> dict:
    """The player as the next frame draws it, read in that frame after the player's own tick (a loaded machine may
    play on for a second between two round trips): each panel, the clock, which end labels are hidden, the clock's
    offset, and the wall seconds since the clock last started."""
    return page.evaluate("""() => new Promise(resolve => requestAnimationFrame(() => resolve({
        panels: Object.fromEntries(prefnav.player.panels.map(({side, t, ended}) => [side, {t, ended}])),
        clock: document.querySelector('#clock').innerText,
        label_hidden: Object.fromEntries(['a', 'b'].map(
            s => [s, !document.querySelector(`#traj-${s} .end-label`).checkVisibility()])),
        offset: prefnav.player.offset, t: prefnav.player.t,
        since_start_s: (performance.now() - prefnav.player.start) / 1000,
    })))""")


def pixel(page, side: str, x_css: float, y_css: float) -> tuple[int, int, int]:
    """The colour of the top-down canvas of drive `side` at CSS pixel (x, y)."""
    return tuple(page.evaluate(
        """([side, x, y]) => {
          const c = document.querySelector(`#traj-${side} canvas.topdown`);
          const k = c.width / c.clientWidth;
          const d = c.getContext("2d").getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data;
          return Array.from(d.slice(0, 3));
        }""", [side, x_css, y_css]))


def to_css(page, side: str, x_m: float, y_m: float) -> tuple[float, float]:
    """World metres to CSS pixels of drive `side`'s top-down canvas, from the player's view (square, centred)."""
    v = page.evaluate("prefnav.player.view")
    w, h = page.evaluate(f"(c => [c.clientWidth, c.clientHeight])(document.querySelector('#traj-{side} .topdown'))")
    s = min(w / (v["x1"] - v["x0"]), h / (v["y1"] - v["y0"]))
    return w / 2 + (x_m - (v["x0"] + v["x1"]) / 2) * s, h / 2 - (y_m - (v["y0"] + v["y1"]) / 2) * s


def close(c, ref, tol: int = 30) -> bool:
    return all(abs(int(a) - int(b)) <= tol for a, b in zip(c, ref, strict=True))


def test_top_down_view_is_zoomed_to_both_drives(browser, tmp_path, local_town):
    ts, media = local_town
    with page_on(browser, tmp_path / "run", ts, media) as (page, errors):
        town = page.evaluate("prefnav.state.town")
        view = page.evaluate("prefnav.player.view")
        m = by_side(page)
        ppm = page.evaluate("prefnav.player.panels.map(p => p.pxPerM)")
        img = page.evaluate("prefnav.player.town && prefnav.player.town.img ? [prefnav.player.town.img.width, "
                            "prefnav.player.town.img.height] : null")
        colours = page.evaluate("""(() => {
          const c = document.querySelector('#traj-a canvas.topdown');
          const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
          const seen = new Set();
          for (let k = 0; k < d.length; k += 4 * 97) seen.add((d[k] << 16) | (d[k + 1] << 8) | d[k + 2]);
          return seen.size;
        })()""")
        camera_shown = page.locator("#traj-b canvas.camera").is_visible()
    assert town is not None and img == [town["width_px"], town["height_px"]]  # the background loaded
    b = np.array([m["a"]["bounds_m"], m["b"]["bounds_m"]])
    union = (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())
    assert view["x0"] <= union[0] and view["y0"] <= union[1] and view["x1"] >= union[2] and view["y1"] >= union[3]
    span = max(view["x1"] - view["x0"], view["y1"] - view["y0"])
    assert 40 <= span <= max(union[2] - union[0], union[3] - union[1]) * 1.3 + 13  # the drives' area, a margin
    assert span < 0.3 * min(town["extent_m"])  # not the whole town
    assert ppm[0] == pytest.approx(ppm[1]) and ppm[0] > 3  # A and B at the same zoom, a few px per metre
    assert colours > 20  # the town's roads, grass and buildings, not a plain ground
    assert camera_shown and errors == []


def test_car_arrow_in_the_drive_colour_at_its_interpolated_position(browser, tmp_path, local_town):
    ts, media = local_town
    with page_on(browser, tmp_path / "run", ts, media) as (page, errors):
        m = by_side(page)
        page.evaluate("prefnavPlayer.seek(0.37)")  # paused at a time between two steps of each drive
        t = page.evaluate("prefnav.player.t")
        drawn = {p["side"]: p for p in panels(page)}
        checks = []
        for side in "ab":
            tr = m[side]["track"]
            tp = min(t, m[side]["duration_s"])
            assert drawn[side]["t"] == pytest.approx(tp)
            x, y = np.interp(tp, tr["t_s"], tr["x_m"]), np.interp(tp, tr["t_s"], tr["y_m"])
            at_car = pixel(page, side, *to_css(page, side, x, y))
            # a place the car will reach later, well away from it now: not yet drawn there
            k = int(np.argmax(np.hypot(np.array(tr["x_m"]) - x, np.array(tr["y_m"]) - y)
                              * (np.array(tr["t_s"]) > tp)))
            far = np.hypot(tr["x_m"][k] - x, tr["y_m"][k] - y) > 10
            ahead = pixel(page, side, *to_css(page, side, tr["x_m"][k], tr["y_m"][k])) if far else None
            checks.append((side, at_car, ahead))
    assert t == pytest.approx(0.37 * max(m["a"]["duration_s"], m["b"]["duration_s"]), abs=0.01)
    for side, at_car, ahead in checks:
        assert close(at_car, COLOR[side]), (side, at_car)
        assert ahead is None or not close(ahead, COLOR[side], 60), (side, ahead)
    assert any(ahead is not None for _, _, ahead in checks) and errors == []


def test_top_down_plays_at_10_frames_per_second_or_more(browser, tmp_path):
    """A 100-s drive (60 sprite frames before) now moves the car at the display's frame rate."""
    with page_on(browser, tmp_path / "run", path_set(4, steps=1000)) as (page, errors):
        assert page.evaluate("prefnav.state.town") is None  # no town: the plain ground
        d = by_side(page)["a"]["duration_s"]
        seen = page.evaluate("""() => new Promise((resolve) => {
          const P = prefnav.player, poses = new Set(), t0 = performance.now(), d0 = P.drawn;
          const step = () => {
            poses.add(`${P.panels[0].pose.x_m},${P.panels[0].pose.y_m}`);
            if (performance.now() - t0 < 2000) requestAnimationFrame(step);
            else resolve({ poses: poses.size, drawn: P.drawn - d0, wall_s: (performance.now() - t0) / 1000 });
          };
          requestAnimationFrame(step);
        })""")
        no_media = page.locator("#traj-a .no-media").is_visible()
    assert d == pytest.approx(100.0)
    assert seen["poses"] / seen["wall_s"] >= 10 and seen["drawn"] / seen["wall_s"] >= 10, seen
    assert not no_media and errors == []


def test_the_shorter_drive_shows_its_end_while_the_longer_plays_on(browser, tmp_path):
    ts = ending_set([np.full(20, MOVING), np.full(60, MOVING)], ("collision", "success"))
    with page_on(browser, tmp_path / "run", ts) as (page, errors):
        q = page.evaluate("prefnav.state.query")
        short = "a" if q["a"] == 0 else "b"
        long_ = "b" if short == "a" else "a"
        # every frame until the short drive ends, its end label stays hidden (read in the page, in the same frame
        # as the player's state: a loaded machine may have played the whole short drive before a first check here)
        early = page.evaluate("""(side) => new Promise(resolve => {
            const label = document.querySelector(`#traj-${side} .end-label`);
            let shown = 0;
            const tick = () => {
                if (prefnav.player.panels.find(p => p.side === side).ended) { resolve(shown); return; }
                if (label.checkVisibility()) shown += 1;
                requestAnimationFrame(tick);
            };
            tick();
        })""", short)
        assert early == 0
        # the first frame with an ended drive: both labels and both panels read in that frame (a stalled page
        # may play on for seconds between two round trips)
        seen = page.evaluate("""([short, long_]) => new Promise(resolve => {
            const tick = () => {
                const ps = prefnav.player.panels;
                if (!ps.some(p => p.ended)) { requestAnimationFrame(tick); return; }
                resolve({
                    label: document.querySelector(`#traj-${short} .end-label`).innerText,
                    long_label_hidden: !document.querySelector(`#traj-${long_} .end-label`).checkVisibility(),
                    panels: ps.map(({side, t, ended, pose}) => ({side, t, ended, pose})),
                });
            };
            tick();
        })""", [short, long_])
        first = {p["side"]: p for p in seen["panels"]}
        label, long_label_hidden = seen["label"], seen["long_label_hidden"]
        later = {p["side"]: p for p in panels(page)}
        for _ in range(100):  # until the long drive has played 0.4 s more (however fast a loaded machine plays)
            if later[long_]["t"] > first[long_]["t"] + 0.4:
                break
            page.wait_for_timeout(100)
            later = {p["side"]: p for p in panels(page)}
        page.wait_for_function("prefnav.player.endedAt > 0", timeout=10_000)
        final = page.locator(f"#traj-{long_} .end-label").inner_text()
        both_ended = all(p["ended"] for p in panels(page))
    assert label == "crashed at 2.0 s" and long_label_hidden
    assert first[short]["ended"] and not first[long_]["ended"]
    assert later[short]["t"] == first[short]["t"] == pytest.approx(2.0)  # the short drive stays at its end
    assert later[long_]["t"] > first[long_]["t"] + 0.4  # while the long one plays on
    assert later[short]["pose"]["x_m"] == pytest.approx(float(ts.states[19, 0]), abs=0.01)
    assert final == "reached the goal at 6.0 s" and both_ended and errors == []


def test_pause_stops_the_clock_and_resumes_from_the_same_time(browser, tmp_path):
    with page_on(browser, tmp_path / "run", path_set(4, steps=300)) as (page, errors):
        page.wait_for_timeout(300)
        page.click("#pause")
        t1 = page.evaluate("prefnav.player.t")
        paused = page.evaluate("prefnav.player.paused")
        label = page.locator("#pause").inner_text()
        focus = page.evaluate("document.activeElement === document.querySelector('#pause')")
        clock = page.locator("#clock").inner_text()
        page.wait_for_timeout(500)
        still = page.evaluate("prefnav.player.t"), page.locator("#clock").inner_text()
        page.click("#pause")
        resumed = next_frame(page)
        page.wait_for_timeout(500)
        later = next_frame(page)
        label2 = page.locator("#pause").inner_text()
        page.evaluate("prefnavPlayer.togglePause()")  # app.js binds Space to it
        space_paused = page.evaluate("prefnav.player.paused")
    assert paused and "Play" in label and not focus and clock.startswith(f"{t1:.1f} / ")
    assert still == (t1, clock)  # nothing moves while paused
    # the clock runs on from where it stopped (not from 0), at 2×
    assert resumed["offset"] == t1 and later["offset"] == t1
    for frame in (resumed, later):
        assert t1 <= frame["t"] <= t1 + 2 * frame["since_start_s"] + 0.05, frame
    assert later["t"] > t1 + 0.6 and "Pause" in label2  # 0.5 s on: at least 1 s played
    assert space_paused and errors == []


def test_replay_one_drive_restarts_only_that_drive(browser, tmp_path):
    ts = ending_set([np.full(30, MOVING), np.full(50, MOVING)], ("timeout", "long_time"))
    with page_on(browser, tmp_path / "run", ts) as (page, errors):
        q = page.evaluate("prefnav.state.query")
        end = {"a": 3.0 if q["a"] == 0 else 5.0, "b": 3.0 if q["b"] == 0 else 5.0}
        page.wait_for_timeout(300)
        page.click("#replay-a")
        during = next_frame(page)  # the first frame after the click, read in that frame
        b_label = page.locator("#traj-b .end-label").inner_text()
        page.wait_for_function("prefnav.player.endedAt > 0", timeout=10_000)
        wall = page.evaluate("(prefnav.player.endedAt - prefnav.player.start) / 1000")
        after = {p["side"]: p for p in panels(page)}
        page.keyboard.press("r")  # both again
        both = next_frame(page)
    a, b = during["panels"]["a"], during["panels"]["b"]
    # A plays from its start (at 2× since the click; however long a loaded machine took to draw that frame)
    assert during["offset"] == 0 and 0 < a["t"] <= 2 * during["since_start_s"] + 0.05, during
    assert a["t"] < end["a"] and not a["ended"] and during["label_hidden"]["a"]
    assert b["t"] == pytest.approx(end["b"]) and b["ended"] and not during["label_hidden"]["b"]  # B at its end
    assert b_label.endswith(f"at {end['b']:.1f} s") and during["clock"].endswith(f"/ {end['a']:.1f} s")
    assert wall == pytest.approx(end["a"] / 2, abs=0.35)  # A's own length at 2×
    assert after["a"]["t"] == pytest.approx(end["a"]) and after["b"]["t"] == pytest.approx(end["b"])
    assert both["offset"] == 0 and errors == []  # both from their start
    for side in "ab":
        panel = both["panels"][side]
        assert 0 < panel["t"] <= 2 * both["since_start_s"] + 0.05 and not panel["ended"], both


FF_TEXT = re.compile(r"⏩ (\d+) s (standing still|crawling)")


@pytest.mark.parametrize("kind, speed, lengths", [("standing still", STILL, (160, 120)),
                                                  ("crawling", CRAWL, (100, 60))])
def test_fast_forward_names_the_stretch(browser, tmp_path, kind, speed, lengths):
    """The indicator says what is skipped and for how long: the simulated seconds left of the stretch."""
    ts = speed_set([np.full(n, speed) for n in lengths])
    with page_on(browser, tmp_path / "run", ts) as (page, errors):
        texts = page.evaluate("""() => new Promise((resolve) => {
          const el = document.querySelector('#fast-forward'), seen = [];
          const step = () => {
            if (!el.hidden && seen[seen.length - 1] !== el.innerText) seen.push(el.innerText);
            if (prefnav.player.endedAt) resolve(seen); else requestAnimationFrame(step);
          };
          prefnavPlayer.play(0);  // from the start, watched from its first frame
          requestAnimationFrame(step);
        })""")
    stretch_s = max(lengths) / 10
    parsed = [FF_TEXT.search(t) for t in texts]
    assert texts and all(parsed), texts
    counts = [int(p.group(1)) for p in parsed]
    assert {p.group(2) for p in parsed} == {kind}
    assert stretch_s - 1 <= counts[0] <= stretch_s and counts == sorted(counts, reverse=True) and counts[-1] >= 1
    assert "both cars stand still or crawl" in texts[0] and errors == []


def test_features_only_drives_show_no_views(browser, tmp_path):
    with page_on(browser, tmp_path / "run", synthetic_set(6, 6, np.random.default_rng(0))) as (page, errors):
        shown = page.evaluate("[...document.querySelectorAll('#traj-a figure, #traj-b figure')].map(f => !f.hidden)")
        no_media = page.locator("#traj-b .no-media").is_visible()
        view = page.evaluate("prefnav.player.view")
        disabled = page.evaluate("document.querySelector('#replay-a').disabled")
    assert shown == [False] * 4 and no_media and view is None and disabled and errors == []
