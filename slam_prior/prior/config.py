"""Architecture configurations of the depth-normal network (one code path, several sizes).

The official Metric3D v2 sizes are `vit_small`, `vit_large` and `vit_giant2`; `tiny` is a small model of
our own, sized to run in real time on a CPU. All widths are channels; the input size is pixels (H, W).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from numbers import Integral

from slam_prior.errors import SlamPriorError

DEPTH_STATES = ("linear", "log")


def check_input_size(size, where: str) -> tuple[int, int]:
    """(H, W) of a network input, pixels: positive multiples of 28 (twice the 14 px ViT patch)."""
    if len(size) != 2 or not all(isinstance(v, Integral) and v > 0 and v % 28 == 0 for v in size):
        raise SlamPriorError(f"{where} {tuple(size)} must be a height and width in multiples of 28 (e.g. 308×532)")
    return int(size[0]), int(size[1])


@dataclass(frozen=True)
class ModelConfig:
    """Widths, depths and inference constants of one network size."""

    name: str
    embed_dim: int  # ViT token width D
    depth: int  # number of transformer blocks
    num_heads: int
    ffn: str = "mlp"  # "mlp" (GELU) or "swiglu"
    ffn_hidden: int = 0  # FFN hidden width; 0 means 4·D
    patch_size: int = 14
    num_registers: int = 4
    pos_grid: int = 37  # the positional embedding is stored for a pos_grid × pos_grid patch grid
    feature_blocks: tuple[int, ...] | None = None  # 1-based blocks whose raw output feeds the decoder;
    # None: the final LayerNorm output feeds all four decoder inputs
    quarter_dim: int = 0  # channels of the 1/4 readout (0 means D/4)
    half_dim: int = 0  # channels of the 1/7 readout (0 means D/2)
    hidden_dim: int = 0  # ConvGRU hidden / context width (0 means D/8)
    depth_head_dim: int = 256
    normal_head_dim: int = 128
    num_bins: int = 256
    min_depth: float = 0.1  # canonical metres
    max_depth: float = 200.0
    iters: int = 4  # refinement iterations
    depth_state: str = "linear"  # refinement state of depth: "linear" (the official s = (d − max)/(max/2),
    # from the bins' expectation) or "log" (s = ln(d / max), from the bins' geometric mean: relative updates)
    input_size: tuple[int, int] = (616, 1064)  # model input (H, W) used by the inference recipe
    canonical_focal: float = 1000.0  # pixels

    def __post_init__(self) -> None:
        if self.ffn not in ("mlp", "swiglu"):
            raise SlamPriorError(f"model config {self.name}: ffn must be 'mlp' or 'swiglu', got {self.ffn!r}")
        if self.depth_state not in DEPTH_STATES:
            raise SlamPriorError(f"model config {self.name}: depth_state must be one of {DEPTH_STATES}")
        if self.embed_dim % self.num_heads:
            raise SlamPriorError(f"model config {self.name}: embed_dim {self.embed_dim} not divisible by heads")
        check_input_size(self.input_size, f"model config {self.name}: input_size")
        if self.feature_blocks is not None:
            if len(self.feature_blocks) != 4 or not all(1 <= b <= self.depth for b in self.feature_blocks):
                raise SlamPriorError(f"model config {self.name}: feature_blocks must be 4 blocks in 1..{self.depth}")

    @property
    def mlp_hidden(self) -> int:
        return self.ffn_hidden or 4 * self.embed_dim

    @property
    def dims(self) -> tuple[int, int, int, int]:
        """Channels of the four reassembled maps at 1/4, 1/7, 1/14, 1/14."""
        d = self.embed_dim
        return (self.quarter_dim or d // 4, self.half_dim or d // 2, d, d)

    @property
    def gru_dim(self) -> int:
        return self.hidden_dim or self.embed_dim // 8

    def to_dict(self) -> dict:
        out = asdict(self)
        out["input_size"] = list(self.input_size)
        out["feature_blocks"] = None if self.feature_blocks is None else list(self.feature_blocks)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SlamPriorError(f"model config has unknown fields {unknown}; was it written by a newer version?")
        data = dict(data)
        data["input_size"] = tuple(data.get("input_size", (616, 1064)))
        if data.get("feature_blocks") is not None:
            data["feature_blocks"] = tuple(data["feature_blocks"])
        return cls(**data)


CONFIGS: dict[str, ModelConfig] = {
    "vit_small": ModelConfig("vit_small", embed_dim=384, depth=12, num_heads=6, iters=4),
    "vit_large": ModelConfig("vit_large", embed_dim=1024, depth=24, num_heads=16, iters=8),
    "vit_giant2": ModelConfig(
        "vit_giant2", embed_dim=1536, depth=40, num_heads=24, ffn="swiglu", ffn_hidden=4096,
        feature_blocks=(10, 20, 30, 40), iters=8,
    ),
    "tiny": ModelConfig(
        "tiny", embed_dim=96, depth=4, num_heads=2, quarter_dim=24, half_dim=48, hidden_dim=16,
        depth_head_dim=32, normal_head_dim=32, num_bins=64, iters=4, input_size=(196, 644),
    ),
}


def get_config(config: str | ModelConfig) -> ModelConfig:
    """A preset by name, or the given config unchanged."""
    if isinstance(config, ModelConfig):
        return config
    if config not in CONFIGS:
        raise SlamPriorError(f"unknown model config {config!r}; choose one of {sorted(CONFIGS)}")
    return CONFIGS[config]
