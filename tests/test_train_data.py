"""Canonical-space data pipeline: CSTM label/image, crops, pads, flips and reading shards."""

import json

import numpy as np
import pytest
import torch

from slam_prior.camera import Pinhole
from slam_prior.errors import SlamPriorError
from slam_prior.geometry.depth_to_normal import depth_to_normal
from slam_prior.io.shard_format import FORMAT
from slam_prior.prior.recipe import MEAN_RGB
from slam_prior.train.data import Augmentation, ShardDataset, canonical_sample, read_index, split_clips

CAM = Pinhole(300.0, 300.0, 79.5, 59.5, 160, 120)
NORMAL = np.array([0.3, -0.4, -0.866])
NORMAL = NORMAL / np.linalg.norm(NORMAL)


def plane_frame(cam=CAM, offset=-4.0):
    """A textured plane n · X = offset seen by `cam`: rgb, z-depth (m) and normals."""
    depth = (offset / (cam.rays() @ NORMAL)).astype(np.float32)
    normal = np.broadcast_to(NORMAL, depth.shape + (3,)).astype(np.float32).copy()
    u, v = cam.pixel_grid().transpose(2, 0, 1)
    rgb = np.stack([u % 256, v % 256, (u + v) % 256], axis=-1).astype(np.uint8)
    return rgb, depth, normal


def metric_depth(sample, focal_c):
    return sample["depth"][0] * sample["intrinsics"][0] / focal_c


@pytest.mark.parametrize("mode", ["label", "image"])
@pytest.mark.parametrize("augment", [False, True])
def test_labels_and_intrinsics_stay_consistent_with_the_geometry(mode, augment):
    rgb, depth, normal = plane_frame()
    aug = Augmentation(flip=1.0) if augment else Augmentation.none()
    rng = np.random.default_rng(4) if augment else None
    s = canonical_sample(rgb, depth, normal, CAM, (56, 84), mode, 500.0, aug, rng)
    assert s["image"].shape == (3, 56, 84) and s["depth"].shape == (1, 56, 84) and s["normal"].shape == (3, 56, 84)
    metric = metric_depth(s, 500.0)
    valid = metric > 0
    assert valid.mean() > 0.8
    # the labelled points, unprojected with the new intrinsics, lie on the plane of the label normals
    # (up to the steps nearest-neighbour resizing leaves; a 1-pixel error of cx would give ~1 cm)
    n = s["normal"][:, valid].mean(axis=1)
    if augment:
        np.testing.assert_allclose(n, NORMAL * [-1, 1, 1], atol=1e-4)  # flipped x
    fx, fy, cx, cy = s["intrinsics"]
    points = Pinhole(fx, fy, cx, cy, 84, 56).unproject_depth(metric)[valid]
    assert np.median(np.abs(points @ n + 4.0)) < 4e-3
    fitted, fit_ok = depth_to_normal(torch.from_numpy(metric)[None, None].double(),
                                     torch.from_numpy(s["intrinsics"]).double())
    cos = np.einsum("chw,c->hw", fitted[0].numpy(), n)[fit_ok[0, 0].numpy()]
    assert np.median(cos) > 0.99


def test_cstm_image_gives_the_canonical_focal_and_metric_depth():
    rgb, depth, normal = plane_frame()
    s = canonical_sample(rgb, depth, normal, CAM, (112, 140), "image", 450.0, Augmentation.none(), None)
    assert s["intrinsics"][0] == pytest.approx(450.0 * round(160 * 1.5) / 240, rel=1e-6)
    # resized by 1.5: the depth stays metric, the window is centred in the 240×180 canonical image
    centre = CAM.scale(1.5).crop((240 - 140) // 2, (180 - 112) // 2, 140, 112)
    assert s["intrinsics"][2] == pytest.approx(centre.cx) and s["intrinsics"][3] == pytest.approx(centre.cy)
    source = depth[int((50 + 34 + 0.5) / 1.5), int((60 + 50 + 0.5) / 1.5)]
    assert s["depth"][0, 50, 60] == pytest.approx(source, rel=1e-5)


def test_cstm_label_scales_the_depth_and_pads_small_images():
    rgb, depth, normal = plane_frame()
    s = canonical_sample(rgb, depth, normal, CAM, (112, 168), "label", 1000.0, Augmentation.none(), None)
    # fit 160×120 into 168×112: factor 112/120 → 149×112, padded left/right by 9 and 10 pixels
    assert s["intrinsics"][0] == pytest.approx(300.0 * 149 / 160, rel=1e-6)
    np.testing.assert_allclose(s["depth"][0, :, 9:158] * s["intrinsics"][0] / 1000.0,
                               depth[np.ix_(np.minimum(((np.arange(112) + 0.5) * 120 / 112).astype(int), 119),
                                            np.minimum(((np.arange(149) + 0.5) * 160 / 149).astype(int), 159))],
                               rtol=1e-5)
    assert (s["depth"][0, :, :9] == 0).all() and (s["depth"][0, :, 158:] == 0).all()
    np.testing.assert_allclose(s["image"][:, :, :9], np.broadcast_to(
        ((np.round(MEAN_RGB) - MEAN_RGB) / np.array([58.395, 57.12, 57.375]))[:, None, None], (3, 112, 9)), atol=1e-6)


def test_photometric_augmentation_changes_colours_not_labels():
    rgb, depth, normal = plane_frame()
    aug = Augmentation(scale_jitter=(1.0, 1.0), flip=0.0)
    plain = canonical_sample(rgb, depth, normal, CAM, (56, 84), "label", 1000.0, Augmentation.none(), None)
    jittered = canonical_sample(rgb, depth, normal, CAM, (56, 84), "label", 1000.0, aug, np.random.default_rng(1))
    assert not np.allclose(plain["image"], jittered["image"])
    assert np.isfinite(jittered["image"]).all()


def write_fake_shards(folder, frames=2, clips=3):
    entries = []
    for c in range(clips):
        rgb, depth, normal = plane_frame(offset=-4.0 - c)
        np.savez_compressed(folder / f"clip_{c:05d}.npz", rgb=np.stack([rgb] * frames),
                            depth=np.stack([depth] * frames), normal=np.stack([normal] * frames).astype(np.float16),
                            K=CAM.K)
        entries.append({"file": f"clip_{c:05d}.npz", "scene": "driving"})
    (folder / "index.json").write_text(json.dumps({"format": FORMAT, "seed": 0, "frames_per_clip": frames,
                                                   "clips": entries}))


def test_dataset_reads_shards_splits_clips_and_draws_per_epoch(tmp_path):
    write_fake_shards(tmp_path)
    train, val = split_clips(read_index(tmp_path), 1)
    assert [c["file"] for c in val] == ["clip_00002.npz"] and len(train) == 2
    ds = ShardDataset(train, (56, 84), augmentation=Augmentation(), seed=3)
    assert len(ds) == 4
    item = ds[1]
    assert item["image"].dtype == torch.float32 and item["depth_mask"].dtype == torch.bool
    assert item["depth_mask"].any() and torch.equal(item["normal_mask"], item["depth_mask"])
    assert torch.equal(ds[1]["image"], item["image"])
    ds.set_epoch(1)
    assert not torch.equal(ds[1]["image"], item["image"])
    val_ds = ShardDataset(val, (56, 84), mode="image", canonical_focal=300.0)
    assert val_ds[0]["intrinsics"][0] == pytest.approx(300.0)
    assert val_ds[0]["depth"][0, 28, 42] == pytest.approx(plane_frame(offset=-6.0)[1][59, 79], rel=1e-3)


def test_missing_or_foreign_shards_raise(tmp_path):
    with pytest.raises(SlamPriorError, match="index.json"):
        read_index(tmp_path)
    (tmp_path / "index.json").write_text(json.dumps({"format": "other", "clips": []}))
    with pytest.raises(SlamPriorError, match="format"):
        read_index(tmp_path)
    write_fake_shards(tmp_path, clips=1)
    with pytest.raises(SlamPriorError, match="hold out"):
        split_clips(read_index(tmp_path), 1)
    with pytest.raises(SlamPriorError, match="CSTM"):
        canonical_sample(*plane_frame(), CAM, (56, 84), "both", 1000.0, Augmentation.none(), None)
