"""Official checkpoints by name: the search order, the recorded checksum, and one clear error offline."""

import cv2
import numpy as np
import pytest

from slam_prior import cli
from slam_prior.errors import SlamPriorError
from slam_prior.prior import official_weights
from slam_prior.prior.official_weights import OFFICIAL, cache_dir, resolve_official, sha256

SMALL = OFFICIAL["metric3d-vit-small"].file


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("SLAM_PRIOR_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("SLAM_PRIOR_WEIGHTS", raising=False)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _offline(spec, target):
    raise OSError("network is unreachable")


def test_names_map_to_the_published_files():
    assert {n: c.file for n, c in OFFICIAL.items()} == {
        "metric3d-vit-small": "metric_depth_vit_small_800k.pth",
        "metric3d-vit-large": "metric_depth_vit_large_800k.pth",
        "metric3d-vit-giant2": "metric_depth_vit_giant2_800k.pth",
    }
    assert [c.config for c in OFFICIAL.values()] == ["vit_small", "vit_large", "vit_giant2"]


def test_search_order_is_weights_folders_then_current_folder_then_cache(home, monkeypatch):
    cache = cache_dir()
    assert cache == home / "home" / "checkpoints"
    cache.mkdir(parents=True)
    (cache / SMALL).write_bytes(b"cached")
    assert resolve_official("metric3d-vit-small", download=False) == (cache / SMALL, "vit_small")
    (home / SMALL).write_bytes(b"here")
    assert resolve_official("metric3d-vit-small", download=False)[0] == home / SMALL
    weights = home / "weights"
    weights.mkdir()
    (weights / SMALL).write_bytes(b"given")
    monkeypatch.setenv("SLAM_PRIOR_WEIGHTS", str(weights))
    assert resolve_official("metric3d-vit-small", download=False)[0] == weights / SMALL


def test_a_download_is_recorded_and_checked_on_later_use(home, monkeypatch):
    def fake_download(spec, target):
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(b"published bytes")
        target.with_name(target.name + ".sha256").write_text(f"{sha256(target)}  {spec.file}\n")

    monkeypatch.setattr(official_weights, "_download", fake_download)
    path, config = resolve_official("metric3d-vit-large")
    assert path == cache_dir() / OFFICIAL["metric3d-vit-large"].file and config == "vit_large"
    monkeypatch.setattr(official_weights, "_download", _offline)
    assert resolve_official("metric3d-vit-large")[0] == path  # found in the cache: no download
    path.write_bytes(b"published byt")  # truncated
    with pytest.raises(SlamPriorError, match="does not match the checksum"):
        resolve_official("metric3d-vit-large")


def test_offline_gives_one_line_naming_the_file_and_where_to_put_it(home, monkeypatch, capsys):
    monkeypatch.setattr(official_weights, "_download", _offline)
    with pytest.raises(SlamPriorError) as info:
        resolve_official("metric3d-vit-giant2")
    message = str(info.value)
    assert "metric_depth_vit_giant2_800k.pth" in message and str(cache_dir()) in message and "\n" not in message
    folder = home / "images"
    folder.mkdir()
    for i in range(2):
        cv2.imwrite(str(folder / f"{i}.png"), np.full((48, 64, 3), 100 + i, np.uint8))
    for argv in (["depth", str(folder / "0.png"), "--prior", "metric3d-vit-small", "--fx", "50"],
                 ["run", str(folder), "--fx", "50", "--prior", "metric3d-vit-small", "--out", str(home / "run")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert SMALL in err and str(cache_dir()) in err, argv
    with pytest.raises(SlamPriorError, match="no official checkpoint named"):
        resolve_official("metric3d-vit-tiny")
