"""Route lengths: the table shipped for Town10HD is the route search's own, and any other town computes its own."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest

from prefnav.rl import routes
from prefnav.sim.env import TownConfig, TownEnv
from prefnav.sim.town10hd import load_town10hd


def test_the_shipped_town10hd_table_is_the_route_search_on_random_rows():
    town = load_town10hd()
    shipped = routes.shipped_route_lengths(town)
    assert shipped is not None and shipped.shape == (town.n_spawn, town.n_spawn)
    rows = np.random.default_rng(29).choice(town.n_spawn, size=3, replace=False)
    fresh = routes.compute_route_lengths(town, sources=rows)
    np.testing.assert_array_equal(shipped[rows], fresh[rows])
    assert np.isfinite(shipped[~np.eye(town.n_spawn, dtype=bool)]).all()  # every spawn pair of Town10HD has a route


@pytest.mark.slow
def test_the_shipped_town10hd_table_is_the_route_search_on_every_row():
    town = load_town10hd()
    np.testing.assert_array_equal(routes.shipped_route_lengths(town), routes.compute_route_lengths(town))


def test_route_lengths_read_the_shipped_table_and_compute_any_other_town(monkeypatch):
    town10hd = load_town10hd()
    small = TownEnv(TownConfig(blocks=(2, 2), camera=False, max_steps=40)).town
    monkeypatch.setattr(routes, "_ROUTE_LENGTHS", {})
    computed = []
    real = routes.compute_route_lengths
    monkeypatch.setattr(routes, "compute_route_lengths", lambda town, sources=None: computed.append(town) or
                        real(town, sources))
    big = routes.route_lengths(town10hd)
    assert computed == [] and not big.flags.writeable
    assert routes.route_lengths(small) is routes.route_lengths(small) and computed == [small]  # once per process
    # the same town with one spawn point moved along its lane is another town: computed, not read
    moved = dataclasses.replace(town10hd, spawn_s_m=town10hd.spawn_s_m + np.eye(1, town10hd.n_spawn)[0])
    assert routes.town_fingerprint(moved) != routes.town_fingerprint(town10hd)
    assert routes.shipped_route_lengths(moved) is None
    wider = dataclasses.replace(town10hd, spec=dataclasses.replace(town10hd.spec, lane_width_m=3.6))
    assert routes.shipped_route_lengths(wider) is None


def test_a_route_file_round_trips_and_bad_files_are_refused(tmp_path):
    lengths = np.array([[np.inf, 3.0], [4.5, np.inf]])
    routes.write_routes(tmp_path / "t.routes.npz", lengths, "ab" * 32)
    back, fingerprint = routes.read_routes(tmp_path / "t.routes.npz")
    np.testing.assert_array_equal(back, lengths)
    assert fingerprint == "ab" * 32

    def npz(**arrays) -> io.BytesIO:
        buf = io.BytesIO()
        np.savez(buf, **{"format_version": np.int64(routes.FORMAT_VERSION), "fingerprint": np.str_("ab" * 32),
                         "lengths": lengths, **arrays})
        buf.seek(0)
        return buf

    bad = {
        "format": npz(format_version=np.int64(99)),
        "sha256": npz(fingerprint=np.str_("not hex")),
        "square float64": npz(lengths=np.ones((2, 3))),
        "≥ 0": npz(lengths=np.array([[np.inf, -1.0], [1.0, np.inf]])),
        "diagonal": npz(lengths=np.array([[0.0, 1.0], [1.0, np.inf]])),
        "nan": npz(lengths=np.array([[np.inf, np.nan], [1.0, np.inf]])),
    }
    for f in bad.values():  # keyed by what each one breaks
        with pytest.raises(routes.RoutesFileError):
            routes.read_routes(f)
    extra = io.BytesIO()
    np.savez(extra, lengths=lengths, other=np.zeros(1))
    extra.seek(0)
    with pytest.raises(routes.RoutesFileError, match="format_version, fingerprint and lengths"):
        routes.read_routes(extra)
    with pytest.raises(routes.RoutesFileError, match="not a route-length file"):
        routes.read_routes(io.BytesIO(b"not an npz"))
    assert not list(tmp_path.glob(".*tmp*"))  # the write left no temporary
