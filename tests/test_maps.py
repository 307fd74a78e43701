"""The packaged Town10HD map (prefnav.maps): it loads, its sha256 is checked, and CARLA's licence travels with it."""

from __future__ import annotations

import gzip
import hashlib
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from prefnav import maps
from prefnav.sim import map_files

ROOT = Path(__file__).resolve().parents[1]
TOWN10HD_SHA256 = "5d883b799f634030af92be1e9d79d107845540ba04338e8c60e095be1aef7be7"  # of the uncompressed file
PACKAGED = ("Town10HD.xodr.gz", "Town10HD.xodr.sha256", "LICENSE-CARLA-maps.txt")


def test_town10hd_loads_as_opendrive_and_matches_its_sha256():
    text = maps.xodr_text("Town10HD")
    assert text.startswith("<?xml") and "<OpenDRIVE>" in text[:200] and text.rstrip().endswith("</OpenDRIVE>")
    assert text.count("<road ") > 100
    assert maps.expected_sha256("Town10HD") == TOWN10HD_SHA256
    assert hashlib.sha256(maps.xodr_bytes("Town10HD")).hexdigest() == TOWN10HD_SHA256


def test_the_carla_licence_lies_beside_the_map():
    folder = Path(maps.__file__).parent
    assert all((folder / name).is_file() for name in PACKAGED)
    notice = maps.license_text()
    assert "MIT license" in notice and "Computer Vision Center" in notice and "Permission is hereby granted" in notice


def _copy_package(tmp_path: Path, monkeypatch) -> Path:
    folder = tmp_path / "maps"
    folder.mkdir()
    for name in PACKAGED:
        shutil.copyfile(Path(maps.__file__).parent / name, folder / name)
    monkeypatch.setattr(map_files, "_file", lambda name: folder / name)  # maps reads its files there
    return folder


def test_a_changed_map_is_refused_with_both_checksums(tmp_path, monkeypatch):
    folder = _copy_package(tmp_path, monkeypatch)
    data = gzip.decompress((folder / "Town10HD.xodr.gz").read_bytes())
    (folder / "Town10HD.xodr.gz").write_bytes(gzip.compress(data.replace(b"<road ", b"<road  ", 1)))
    with pytest.raises(maps.MapChecksumError, match=f"expected {TOWN10HD_SHA256}.*reinstall prefnav"):
        maps.xodr_text("Town10HD")


def test_a_truncated_gzip_is_refused(tmp_path, monkeypatch):
    folder = _copy_package(tmp_path, monkeypatch)
    packed = (folder / "Town10HD.xodr.gz").read_bytes()
    (folder / "Town10HD.xodr.gz").write_bytes(packed[: len(packed) // 2])
    with pytest.raises(maps.MapChecksumError, match="not a readable gzip file"):
        maps.xodr_text("Town10HD")


def test_an_unknown_map_names_the_packaged_ones():
    with pytest.raises(ValueError, match="no packaged map 'Town99'.*Town10HD"):
        maps.xodr_text("Town99")


def test_carla_map_without_the_client_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "carla", None)  # `import carla` raises ImportError
    with pytest.raises(ImportError, match=r"prefnav\[carla\]"):
        maps.carla_map("Town10HD")


def test_pyproject_ships_the_maps_folder():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "maps/*" in cfg["tool"]["setuptools"]["package-data"]["prefnav"]


def test_a_built_wheel_carries_the_map_and_its_licence(tmp_path):
    pytest.importorskip("setuptools", reason="building a wheel needs setuptools")
    src = tmp_path / "src"
    for name in ("pyproject.toml", "README.md"):
        shutil.copyfile(ROOT / name, tmp_path / name)
    shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(tmp_path / "dist"), str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("prefnav-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {f"prefnav/maps/{name}" for name in PACKAGED} | {"prefnav/maps/__init__.py"} <= names
