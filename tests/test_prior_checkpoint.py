"""Checkpoint key mapping (official manifests, both directions), strict loading errors, our own format."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from prior_support import METRIC3D, golden_state, one_torch_thread  # noqa: F401

from slam_prior.errors import SlamPriorError
from slam_prior.prior import DepthPrior, build_model, official_keys
from slam_prior.prior.checkpoint import (
    detect_official_config,
    model_from_official,
    ours_to_official,
    save_checkpoint,
    strict_load,
)
from slam_prior.prior.config import CONFIGS, ModelConfig

VARIANTS = ("vit_small", "vit_large", "vit_giant2")
METADATA = {"training_data": "synthetic scenes", "cstm_mode": "label", "canonical_focal": 1000.0,
            "metrics": {"abs_rel": 0.12}}


def manifest(variant: str) -> dict:
    path = METRIC3D / f"manifest_{variant}.json"
    if not path.is_file():
        pytest.skip(f"{path} not found")
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def golden_small() -> dict:
    return golden_state("small")


@pytest.mark.parametrize("variant", VARIANTS)
def test_manifest_maps_key_for_key_and_shape_for_shape(variant):
    m = manifest(variant)
    with torch.device("meta"):
        ours = {k: tuple(v.shape) for k, v in build_model(variant).state_dict().items()}
    official = {e["name"]: tuple(e["shape"]) for e in m["keys"]}
    assert len(official) == m["n_keys"]
    reached = {}
    for name, shape in official.items():
        key = official_keys.to_ours(name)
        assert key in ours, f"{name} maps to {key}, not a model key"
        assert ours[key] == shape, f"{name}: {shape} vs model {ours[key]}"
        reached.setdefault(key, []).append(name)
    assert set(reached) == set(ours), f"model keys not in the checkpoint: {sorted(set(ours) - set(reached))}"
    exported = {name for key in ours for name in official_keys.to_official(key)}
    assert exported == set(official)
    for key in ours:
        names = official_keys.to_official(key)
        assert sorted(names) == sorted(reached[key])
        assert all(official_keys.to_ours(n) == key for n in names)
    aliases = {n: official_keys.to_official(official_keys.to_ours(n))[0] for n in official if
               official_keys.to_official(official_keys.to_ours(n))[0] != n}
    assert aliases == m["aliases"]
    assert sum(int(np.prod(s)) for s in ours.values()) == m["n_params"]
    for extra in m["model_only_keys"]:
        assert extra["name"].removeprefix("depth_model.") in official_keys.IGNORED_OFFICIAL_KEYS


@pytest.mark.parametrize("variant", VARIANTS)
def test_official_size_is_recognised_from_shapes(variant):
    state = {e["name"]: torch.empty(e["shape"], device="meta") for e in manifest(variant)["keys"]}
    assert detect_official_config(state, "test").name == variant


def test_golden_official_dict_loads_and_exports_back_identically(golden_small):
    model, metadata = model_from_official(dict(golden_small), "golden", expected="vit_small")
    assert metadata["cstm_mode"] == "label" and metadata["canonical_focal"] == 1000.0
    exported = ours_to_official(model.state_dict())
    assert list(sorted(exported)) == list(sorted(golden_small))
    for key, value in golden_small.items():
        assert torch.equal(exported[key], value), key


def test_mask_token_is_accepted_and_ignored(golden_small):
    state = dict(golden_small)
    state["depth_model.encoder.mask_token"] = torch.zeros(1, 384)
    model, _ = model_from_official(state, "with mask_token")
    assert "encoder.mask_token" not in model.state_dict()


@pytest.mark.parametrize(
    "edit, named",
    [
        (lambda s: s.pop("depth_model.decoder.update_block.mask.2.bias"),
         "depth_model.decoder.update_block.mask.2.bias"),
        (lambda s: s.__setitem__("depth_model.decoder.extra_head.weight", torch.zeros(3)),
         "depth_model.decoder.extra_head.weight"),
        (lambda s: s.__setitem__("depth_model.decoder.depth_regressor.0.weight", torch.zeros(256, 95, 3, 3)),
         "depth_model.decoder.depth_regressor.0.weight"),
        (lambda s: s.__setitem__("encoder.norm.weight", torch.zeros(384)), "encoder.norm.weight"),
        (lambda s: s.__setitem__("depth_model.decoder.context_feature_encoder.outputs08.1.0.downsample.1.bias",
                                 torch.ones(48)), "outputs08.1.0.downsample.1.bias"),
    ],
    ids=["missing", "unexpected", "mis-shaped", "no-prefix", "alias-differs"],
)
def test_strict_loading_names_the_offending_key(golden_small, edit, named):
    state = dict(golden_small)
    edit(state)
    with pytest.raises(SlamPriorError, match=named.replace(".", r"\.")):
        model_from_official(state, "edited")


def test_checkpoint_of_another_size_is_refused(golden_small):
    with pytest.raises(SlamPriorError, match="vit_small model, but vit_large was requested"):
        model_from_official(dict(golden_small), "golden", expected="vit_large")


def test_own_format_round_trip(tmp_path):
    torch.manual_seed(0)
    model = build_model("tiny").eval()
    path = save_checkpoint(tmp_path / "tiny.pth", model, METADATA)
    prior = DepthPrior.from_checkpoint(path)
    assert prior.config == model.config and prior.metadata == METADATA
    loaded = prior.model.state_dict()
    for key, value in model.state_dict().items():
        assert torch.equal(loaded[key], value), key
    x = torch.randn(1, 3, 196, 644)
    model = model.to(memory_format=torch.channels_last)  # as DepthPrior runs it: the same convolution kernels
    with torch.no_grad():
        assert torch.equal(prior.model(x)["depth"], model(x)["depth"])
    with pytest.raises(SlamPriorError, match="tiny model, but vit_small was requested"):
        DepthPrior.from_checkpoint(path, model="vit_small")


def test_own_format_with_weights_of_another_size_names_keys(tmp_path):
    tiny_state = build_model("tiny").state_dict()
    payload = {"format": "slam_prior.depth_normal", "version": 1, "metadata": METADATA,
               "config": build_model("tiny").config.to_dict() | {"embed_dim": 128, "num_heads": 2},
               "state_dict": tiny_state}
    torch.save(payload, tmp_path / "bad.pth")
    with pytest.raises(SlamPriorError, match=r"mis-shaped keys encoder\.cls_token"):
        DepthPrior.from_checkpoint(tmp_path / "bad.pth")


def test_bad_metadata_and_unknown_files_are_refused(tmp_path):
    with pytest.raises(SlamPriorError, match="cstm_mode"):
        save_checkpoint(tmp_path / "x.pth", build_model("tiny"), METADATA | {"cstm_mode": "both"})
    assert not (tmp_path / "x.pth").exists()
    with pytest.raises(SlamPriorError, match="not found"):
        DepthPrior.from_checkpoint(tmp_path / "absent.pth")
    (tmp_path / "text.pth").write_text("not a checkpoint")
    with pytest.raises(SlamPriorError, match="cannot read checkpoint"):
        DepthPrior.from_checkpoint(tmp_path / "text.pth")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "foreign.pth")
    with pytest.raises(SlamPriorError, match="neither an official"):
        DepthPrior.from_checkpoint(tmp_path / "foreign.pth")


def test_from_pretrained_lists_available_names():
    with pytest.raises(SlamPriorError, match="available"):
        DepthPrior.from_pretrained("metric3d_vit_small")


def test_strict_load_into_a_live_model_keeps_its_parameters():
    torch.manual_seed(1)
    source, target = build_model("tiny"), build_model("tiny")
    before = [id(p) for p in target.parameters()]
    strict_load(target, source.state_dict(), "resume")
    assert [id(p) for p in target.parameters()] == before
    assert all(torch.equal(a, b) for a, b in zip(source.parameters(), target.parameters(), strict=True))


def test_config_dict_round_trip_and_unknown_fields():
    for config in CONFIGS.values():
        assert ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(SlamPriorError, match="unknown fields"):
        ModelConfig.from_dict(CONFIGS["tiny"].to_dict() | {"depth_scale": 2})
    with pytest.raises(SlamPriorError, match="multiples of 28"):
        ModelConfig.from_dict(CONFIGS["tiny"].to_dict() | {"input_size": [200, 644]})
