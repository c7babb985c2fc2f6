"""Checkpoints: strict loading of official Metric3D v2 files and our own format, saving our format.

Official: a dict with `model_state_dict` holding `depth_model.encoder.*` / `depth_model.decoder.*`; the
size is recognised from the tensor shapes. Ours: {"format", "version", "config", "state_dict",
"metadata"} where metadata records the training data, the CSTM mode, the canonical focal and metrics.
Every key must map to exactly one model tensor of the same shape, and every model tensor must be
provided: anything else is a SlamPriorError that names the key.
"""

from __future__ import annotations

import logging
from pathlib import Path

import torch

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write
from slam_prior.prior import official_keys
from slam_prior.prior.canonical import CSTM_MODES
from slam_prior.prior.config import CONFIGS, ModelConfig
from slam_prior.prior.model import DepthNormalNet

log = logging.getLogger(__name__)

FORMAT = "slam_prior.depth_normal"
VERSION = 1
OFFICIAL_METADATA = {
    "training_data": "official Metric3D v2 release (mixed public datasets)",
    "cstm_mode": "label",
    "canonical_focal": 1000.0,
    "metrics": {},
}


def check_metadata(metadata: dict, where: str) -> dict:
    """Validate the metadata of our format: training_data (str), cstm_mode, canonical_focal > 0, metrics."""
    missing = [k for k in ("training_data", "cstm_mode", "canonical_focal", "metrics") if k not in metadata]
    if missing:
        raise SlamPriorError(f"{where}: checkpoint metadata lacks {missing}")
    if metadata["cstm_mode"] not in CSTM_MODES:
        raise SlamPriorError(f"{where}: cstm_mode must be one of {CSTM_MODES}, got {metadata['cstm_mode']!r}")
    if not float(metadata["canonical_focal"]) > 0:
        raise SlamPriorError(f"{where}: canonical_focal must be positive, got {metadata['canonical_focal']!r}")
    return dict(metadata)


def _describe(keys: list[str], limit: int = 5) -> str:
    more = f" and {len(keys) - limit} more" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def strict_load(model: torch.nn.Module, state: dict, where: str, official_name=None) -> None:
    """Load `state` (our key names) into `model`; raise naming each missing, unexpected or mis-shaped key.

    `official_name(our_key)` gives the file's name for a key in messages, when the file uses other names.
    """
    name = official_name or (lambda k: k)
    expected = model.state_dict()
    unexpected = sorted(k for k in state if k not in expected)
    missing = sorted(name(k) for k in expected if k not in state)
    shapes = [
        f"{name(k)} {tuple(v.shape)} (model expects {tuple(expected[k].shape)})"
        for k, v in state.items() if k in expected and tuple(v.shape) != tuple(expected[k].shape)
    ]
    problems = []
    if unexpected:
        problems.append(f"unexpected keys {_describe(unexpected)}")
    if missing:
        problems.append(f"missing keys {_describe(missing)}")
    if shapes:
        problems.append(f"mis-shaped keys {_describe(shapes)}")
    if problems:
        raise SlamPriorError(
            f"{where}: checkpoint does not fit the {model.config.name} model: " + "; ".join(problems)
            + ". Check that the file is complete and of the requested size."
        )
    if any(p.is_meta for p in model.parameters()):  # built without storage: take the tensors themselves
        state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
        model.load_state_dict(state, strict=True, assign=True)
    else:  # copy into the existing parameters, so optimisers holding them stay valid
        model.load_state_dict(state, strict=True)


def official_to_ours(official_state: dict, where: str) -> dict:
    """Rename an official state dict to our keys; aliases must carry identical tensors."""
    state, unknown = {}, []
    for key, value in official_state.items():
        if key.removeprefix(official_keys.OFFICIAL_PREFIX) in official_keys.IGNORED_OFFICIAL_KEYS:
            continue
        ours = official_keys.to_ours(key) if key.startswith(official_keys.OFFICIAL_PREFIX) else None
        if ours is None:
            unknown.append(key)
        elif ours in state:
            if not torch.equal(state[ours], value):
                raise SlamPriorError(f"{where}: aliased keys for {ours} hold different tensors ({key})")
        else:
            state[ours] = value
    if unknown:
        raise SlamPriorError(f"{where}: unexpected keys {_describe(sorted(unknown))} (not a Metric3D v2 ViT file?)")
    return state


def ours_to_official(state: dict) -> dict:
    """Our state dict under official names, aliases included (the layout of the released files)."""
    return {name: value for key, value in state.items() for name in official_keys.to_official(key)}


def detect_official_config(official_state: dict, where: str) -> ModelConfig:
    """The preset whose ViT width, depth and FFN kind match the official tensors."""
    pos = official_state.get(official_keys.OFFICIAL_PREFIX + "encoder.pos_embed")
    if pos is None:
        raise SlamPriorError(f"{where}: missing key depth_model.encoder.pos_embed; not a Metric3D v2 ViT checkpoint")
    prefix = official_keys.OFFICIAL_PREFIX + "encoder.blocks.0."
    depth = len({k[len(prefix):].split(".")[0] for k in official_state if k.startswith(prefix)})
    ffn = "swiglu" if any(".mlp.w12." in k for k in official_state) else "mlp"
    dim = int(pos.shape[-1])
    for config in CONFIGS.values():
        if (config.embed_dim, config.depth, config.ffn) == (dim, depth, ffn):
            return config
    raise SlamPriorError(
        f"{where}: no known model size has width {dim}, {depth} blocks and a {ffn} FFN; "
        f"supported official sizes: vit_small, vit_large, vit_giant2"
    )


def _read(path: Path) -> dict:
    if not path.is_file():
        raise SlamPriorError(f"{path}: checkpoint file not found; pass the path of a .pth file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or foreign files
        raise SlamPriorError(f"{path}: cannot read checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(obj, dict):
        raise SlamPriorError(f"{path}: checkpoint is a {type(obj).__name__}, expected a dict")
    return obj


def load_checkpoint(path: str | Path, expected: str | None = None) -> tuple[DepthNormalNet, dict]:
    """Build and fill the network stored at `path`; return (model in eval mode on CPU, metadata).

    expected: a config name the checkpoint must have (e.g. "vit_small"), or None to accept any.
    """
    path = Path(path)
    obj = _read(path)
    if official_keys.CONTAINER_KEY in obj:
        model, metadata = model_from_official(obj[official_keys.CONTAINER_KEY], str(path), expected)
    elif obj.get("format") == FORMAT:
        model, metadata = model_from_ours(obj, str(path), expected)
    else:
        raise SlamPriorError(
            f"{path}: neither an official Metric3D v2 checkpoint (no '{official_keys.CONTAINER_KEY}') "
            f"nor a {FORMAT} checkpoint"
        )
    log.info("loaded %s model from %s", model.config.name, path)
    return model.eval(), metadata


def model_from_official(official_state: dict, where: str, expected: str | None = None):
    """(model, metadata) from an official `model_state_dict`; the size is recognised from its shapes."""
    config = detect_official_config(official_state, where)
    _check_expected(config, expected, where)
    model = _empty_model(config)
    strict_load(model, official_to_ours(official_state, where), where, _main_official_name)
    return model, dict(OFFICIAL_METADATA)


def model_from_ours(payload: dict, where: str, expected: str | None = None):
    """(model, metadata) from a payload of our format."""
    if payload.get("version") != VERSION:
        raise SlamPriorError(f"{where}: checkpoint format version {payload.get('version')} is not {VERSION}")
    config = ModelConfig.from_dict(payload["config"])
    _check_expected(config, expected, where)
    metadata = check_metadata(payload.get("metadata", {}), where)
    model = _empty_model(config)
    strict_load(model, payload["state_dict"], where)
    return model, metadata


def _empty_model(config: ModelConfig) -> DepthNormalNet:
    """The network without allocated weights; loading assigns the checkpoint tensors."""
    with torch.device("meta"):
        return DepthNormalNet(config)


def _main_official_name(our_key: str) -> str:
    names = official_keys.to_official(our_key)
    return names[0] if names else our_key


def _check_expected(config: ModelConfig, expected: str | None, where: str) -> None:
    if expected is not None and config.name != expected:
        raise SlamPriorError(f"{where}: checkpoint holds a {config.name} model, but {expected} was requested")


def save_checkpoint(path: str | Path, model: DepthNormalNet, metadata: dict) -> Path:
    """Write our format atomically: config, state dict (CPU tensors) and checked metadata."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": model.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "metadata": check_metadata(metadata, str(path)),
    }
    return atomic_write(path, lambda tmp: torch.save(payload, tmp))
