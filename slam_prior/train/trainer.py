"""Trainer of the depth-normal network: one CPU process, or several under `torchrun` (DDP).

The process group uses gloo on CPU and nccl on CUDA; the device is chosen per local rank. AdamW with a
linear warm-up and a polynomial decay; the γ-weighted sequence loss of objective.py; validation AbsRel
and δ1 on held-out clips (canonical depths, see data.py). Rank 0 writes into `out`:

    model.pth        the network in our checkpoint format (slam_prior.prior.checkpoint.save_checkpoint),
                     metadata: training data, CSTM mode, canonical focal, step, last validation metrics
    train_state.pth  everything needed to resume: model, optimiser, schedule, step, epoch, settings
    history.json     logged losses and validation metrics per step
    best_model.pth   model.pth of the step with the lowest validation AbsRel so far (kept when a later
                     part of the run drifts)

All three are written atomically. Running again with the same `out` resumes from train_state.pth: the
step count, optimiser and schedule continue; the data restarts at the next epoch.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, RandomSampler

from slam_prior.errors import SlamPriorError
from slam_prior.evaluation.depth import depth_metrics
from slam_prior.io.atomic import atomic_write, atomic_write_text
from slam_prior.prior import build_model, get_config
from slam_prior.prior.checkpoint import load_checkpoint, save_checkpoint, strict_load
from slam_prior.prior.config import ModelConfig
from slam_prior.prior.device import autocast, resolve_device
from slam_prior.progress import Progress
from slam_prior.train.data import Augmentation, ShardDataset, read_index, split_clips
from slam_prior.train.objective import LossSettings, sequence_loss

log = logging.getLogger(__name__)

STATE_FORMAT = "slam_prior.train_state"


@dataclass
class TrainSettings:
    """Everything that defines a training run (stored in train_state.pth)."""

    shards: str
    out: str
    config: str = "tiny"
    steps: int = 1000
    batch_size: int = 4  # per process
    crop: tuple[int, int] | None = None  # network input (H, W) pixels; None: the config's input_size
    input_size: tuple[int, int] | None = None  # inference input (H, W) the images are fitted into before
    # cropping (CSTM label / none); None: the config's input_size
    cstm_mode: str = "label"
    canonical_focal: float | None = None  # pixels; None: the config's
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup: int = 50  # steps
    decay_power: float = 0.9
    min_lr_ratio: float = 0.01
    grad_clip: float = 1.0
    val_clips: int = 2
    val_every: int = 100
    log_every: int = 10
    save_every: int = 100
    seed: int = 0
    workers: int = 0
    device: str = "auto"  # "auto": cuda:<local rank> when available, else cpu
    precision: str = "auto"  # network forward/backward: "auto" (bf16 autocast on CUDA and on CPUs with native
    # bf16), "bf16" or "fp32"; weights, optimiser and losses stay float32
    unlabelled_driving: float = 0.5  # fraction of driving clips whose normal labels are not used
    time_limit: float | None = None  # seconds of this run() after which training stops (and saves)
    init: str | None = None  # checkpoint (our format) whose weights start the run; None: fresh weights
    compile_losses: bool = False  # run the losses through torch.compile (needs a C++ compiler on CPU): the
    # first step then takes ~1 min longer, later ones are faster (eval/results/train_throughput.md)
    init_encoder: str | None = None  # checkpoint whose ViT encoder starts the run under a fresh decoder (as the
    # paper starts from a pre-trained ViT); exclusive with `init`
    iters: int | None = None  # refinement iterations; None: the config's (or the init checkpoint's)
    losses: LossSettings = field(default_factory=LossSettings)

    def model_config(self) -> ModelConfig:
        config = get_config(self.config)
        return replace(config, iters=self.iters) if self.iters else config

    def input_crop(self) -> tuple[int, int]:
        crop = self.crop or self.model_config().input_size
        return int(crop[0]), int(crop[1])

    def focal(self) -> float:
        return float(self.canonical_focal or self.model_config().canonical_focal)

    def as_dict(self) -> dict:
        out = asdict(self)
        out["crop"] = list(self.input_crop())
        return out

    @classmethod
    def from_dict(cls, data: dict) -> TrainSettings:
        data = dict(data)
        data["losses"] = LossSettings(**data.get("losses", {}))
        data["crop"] = tuple(data["crop"]) if data.get("crop") else None
        data["input_size"] = tuple(data["input_size"]) if data.get("input_size") else None
        return cls(**data)


def learning_rate_factor(step: int, settings: TrainSettings) -> float:
    """Multiplier of the base LR at `step` (0-based): linear warm-up, then (1 − progress)^power decay."""
    if step < settings.warmup:
        return (step + 1) / settings.warmup
    progress = min((step - settings.warmup) / max(settings.steps - settings.warmup, 1), 1.0)
    return settings.min_lr_ratio + (1 - settings.min_lr_ratio) * (1 - progress) ** settings.decay_power


def training_loss(network: torch.nn.Module, batch: dict, losses: LossSettings, generator: torch.Generator,
                  device: torch.device, precision: str,
                  objective=sequence_loss) -> tuple[torch.Tensor, dict[str, float]]:
    """(total loss, weighted terms) of one batch as training computes them: the batch moved to `device`, the
    network under `precision` (autocast) on a channels_last image, the outputs and `objective` (sequence_loss
    or a compiled version of it) in float32."""
    batch = {k: v.to(device) for k, v in batch.items()}
    with autocast(device, precision):
        outputs = network(batch["image"].contiguous(memory_format=torch.channels_last))
    outputs = {k: [v.float() for v in value] if isinstance(value, list) else value.float()
               for k, value in outputs.items()}
    return objective(outputs, batch, losses, generator)


def with_encoder_of(model: torch.nn.Module, checkpoint: str) -> torch.nn.Module:
    """`model` with the ViT encoder weights of `checkpoint` (same config), its decoder left as it is."""
    source = load_checkpoint(checkpoint)[0]
    if source.config != model.config:
        raise SlamPriorError(f"{checkpoint}: its network is a {source.config.name} of another shape than the "
                             f"{model.config.name} being trained; give a checkpoint of the same config")
    model.encoder.load_state_dict(source.encoder.state_dict())
    return model


def parameter_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    """AdamW groups: weight decay on matrices and kernels, none on biases, norms, tokens and embeddings."""
    decay, plain = [], []
    for name, p in model.named_parameters():
        no_decay = p.ndim < 2 or name.endswith(("pos_embed", "cls_token", "register_tokens"))
        (plain if no_decay else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": plain, "weight_decay": 0.0}]


@dataclass
class Distributed:
    """Rank layout of this process; world 1 when not started by torchrun."""

    rank: int = 0
    local_rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_environment(cls) -> Distributed:
        return cls(int(os.environ.get("RANK", 0)), int(os.environ.get("LOCAL_RANK", 0)),
                   int(os.environ.get("WORLD_SIZE", 1)))


def choose_device(name: str, ranks: Distributed) -> torch.device:
    if name == "auto":
        name = f"cuda:{ranks.local_rank}" if torch.cuda.is_available() else "cpu"
    return resolve_device(name)


def scale_correlation(predicted_medians: list[float], true_medians: list[float]) -> float:
    """Pearson correlation across images of log predicted and log true median depth: ~0 when the network
    gives every image the same depth level (it has not learned scale from image content yet), 1 when its
    per-image scale follows the truth; 0 when either side does not vary."""
    pred, true = np.log(predicted_medians), np.log(true_medians)
    if len(pred) < 2 or pred.std() == 0 or true.std() == 0:
        return 0.0
    return float(np.corrcoef(pred, true)[0, 1])


@torch.no_grad()
def depth_accuracy(model: torch.nn.Module, data: ShardDataset, device: torch.device, batch_size: int = 4,
                   precision: str = "auto") -> dict[str, float]:
    """Mean AbsRel and δ1 of the model's final depth over the frames of `data` that have valid labels
    (canonical depths: both metrics are scale-equivariant, so they equal the metric ones), and the
    `scale_correlation` of their per-image median depths."""
    model.eval()
    abs_rel, delta1, predicted_medians, true_medians = [], [], [], []
    for batch in DataLoader(data, batch_size, shuffle=False):
        with autocast(device, precision):
            pred = model(batch["image"].to(device), all_iterations=False)["depth"].float().cpu()
        for p, g, m in zip(pred[:, 0].numpy(), batch["depth"][:, 0].numpy(), batch["depth_mask"][:, 0].numpy(),
                           strict=True):
            if m.any():
                metrics = depth_metrics(p, g, mask=m)
                abs_rel.append(metrics.abs_rel)
                delta1.append(metrics.delta1)
                predicted_medians.append(float(np.median(p[m])))
                true_medians.append(float(np.median(g[m])))
    return {"abs_rel": float(np.mean(abs_rel)), "delta1": float(np.mean(delta1)),
            "scale_correlation": scale_correlation(predicted_medians, true_medians)}


class Trainer:
    """Build data, model and optimiser from TrainSettings; `run()` trains to `settings.steps`.

    model: a network to train instead of a fresh `build_model(settings.config)` (e.g. fine-tuning, or an
    experimental variant; its config name must be `settings.config`).
    """

    def __init__(self, settings: TrainSettings, model: torch.nn.Module | None = None) -> None:
        self.settings = settings
        self.ranks = Distributed.from_environment()
        self.device = choose_device(settings.device, self.ranks)
        if self.ranks.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if self.device.type == "cuda" else "gloo")
        if self.device.type == "cuda":
            torch.cuda.set_device(self.device)
        self.out = Path(settings.out)
        torch.manual_seed(settings.seed + self.ranks.rank)
        train_clips, val_clips = split_clips(read_index(settings.shards), settings.val_clips)
        config = settings.model_config()
        depth_range = (config.min_depth, config.max_depth)
        common = {"crop": settings.input_crop(), "mode": settings.cstm_mode, "canonical_focal": settings.focal(),
                  "depth_range": depth_range, "input_size": settings.input_size or config.input_size}
        self.train_data = ShardDataset(train_clips, augmentation=Augmentation(), seed=settings.seed,
                                       unlabelled_driving=settings.unlabelled_driving, **common)
        self.val_data = ShardDataset(val_clips, **common) if val_clips else None
        if settings.init and settings.init_encoder:
            raise SlamPriorError("trainer: give either init (all weights) or init_encoder, not both")
        if model is None and settings.init:
            model = load_checkpoint(settings.init)[0]  # a resume then replaces these weights by the saved ones
        if model is None and settings.init_encoder:
            model = with_encoder_of(build_model(config), settings.init_encoder)
        if model is not None and model.config.name != config.name:
            raise SlamPriorError(f"trainer: the given model is a {model.config.name}, settings ask for {config.name}")
        if model is not None and settings.iters:
            model.set_iterations(settings.iters)
        self.model = (model if model is not None else build_model(config)).to(self.device)
        self.model = self.model.to(memory_format=torch.channels_last)  # faster convolutions on CPU (oneDNN)
        self.optimizer = torch.optim.AdamW(parameter_groups(self.model, settings.weight_decay), lr=settings.lr)
        self.schedule = torch.optim.lr_scheduler.LambdaLR(
            self.optimizer, lambda step: learning_rate_factor(step, settings))
        self.objective = torch.compile(sequence_loss) if settings.compile_losses else sequence_loss
        self.step, self.epoch, self.history = 0, 0, []
        self.generator = torch.Generator().manual_seed(settings.seed * 1000 + self.ranks.rank)
        self._resume()
        self.network = (DistributedDataParallel(self.model, device_ids=[self.device.index]
                                                if self.device.type == "cuda" else None)
                        if self.ranks.world > 1 else self.model)

    # ---------------------------------------------------------------------------------------- state
    @property
    def state_path(self) -> Path:
        return self.out / "train_state.pth"

    def _resume(self) -> None:
        if not self.state_path.is_file():
            return
        state = torch.load(self.state_path, map_location="cpu", weights_only=True)
        if state.get("format") != STATE_FORMAT:
            raise SlamPriorError(f"{self.state_path}: not a training state; choose another --out folder")
        saved = TrainSettings.from_dict(state["settings"])
        if saved.config != self.settings.config or saved.cstm_mode != self.settings.cstm_mode:
            raise SlamPriorError(
                f"{self.state_path}: holds a {saved.config}/{saved.cstm_mode} run, not "
                f"{self.settings.config}/{self.settings.cstm_mode}; choose another --out folder"
            )
        saved_iters = state.get("iters", self.model.config.iters)  # states from before the count was kept
        if self.settings.iters and self.settings.iters != saved_iters:
            raise SlamPriorError(f"{self.state_path}: holds a run with {saved_iters} refinement iterations, not "
                                 f"{self.settings.iters}; choose another --out folder")
        self.model.set_iterations(saved_iters)  # the count the run trained with, whatever --iters says now
        strict_load(self.model, state["model"], str(self.state_path))
        self.model.to(self.device)
        self.optimizer.load_state_dict(state["optimizer"])
        self.schedule.load_state_dict(state["schedule"])
        # the schedule of these settings: --steps may have grown, --lr may have been lowered after a divergence
        self.schedule.base_lrs = [self.settings.lr] * len(self.optimizer.param_groups)
        for group in self.optimizer.param_groups:
            group["initial_lr"] = self.settings.lr
            group["lr"] = self.settings.lr * learning_rate_factor(state["step"], self.settings)
        self.step, self.epoch, self.history = state["step"], state["epoch"] + 1, state["history"]
        self.generator.set_state(state["generator"])
        log.info("resumed from %s at step %d", self.state_path, self.step)

    def save(self) -> None:
        """Write model.pth, train_state.pth and history.json (rank 0 only)."""
        if not self.ranks.main:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        save_checkpoint(self.out / "model.pth", self.model, self.metadata())
        state = {
            "format": STATE_FORMAT, "settings": self.settings.as_dict(), "step": self.step, "epoch": self.epoch,
            "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            "optimizer": self.optimizer.state_dict(), "schedule": self.schedule.state_dict(),
            "history": self.history, "generator": self.generator.get_state(), "iters": self.model.config.iters,
        }
        atomic_write(self.state_path, lambda tmp: torch.save(state, tmp))
        atomic_write_text(self.out / "history.json", json.dumps(self.history, indent=1) + "\n")

    def metadata(self) -> dict:
        validations = [h for h in self.history if "abs_rel" in h]
        metrics = {k: validations[-1][k] for k in ("step", "abs_rel", "delta1")} if validations else {}
        return {
            "training_data": f"synthetic shards {self.settings.shards} ({len(self.train_data.clips)} clips)",
            "cstm_mode": self.settings.cstm_mode,
            "canonical_focal": self.settings.focal(),
            "metrics": metrics,
            "step": self.step,
            "crop": list(self.settings.input_crop()),
            "init": self.settings.init,
            "init_encoder": self.settings.init_encoder,
        }

    # ---------------------------------------------------------------------------------------- loops
    def _loader(self) -> DataLoader:
        if self.ranks.world > 1:
            sampler = DistributedSampler(self.train_data, self.ranks.world, self.ranks.rank, seed=self.settings.seed)
            sampler.set_epoch(self.epoch)
        else:
            sampler = RandomSampler(self.train_data, generator=torch.Generator().manual_seed(
                self.settings.seed * 7919 + self.epoch))
        self.train_data.set_epoch(self.epoch)
        return DataLoader(self.train_data, self.settings.batch_size, sampler=sampler, drop_last=True,
                          num_workers=self.settings.workers)

    def train_step(self, batch: dict) -> dict[str, float]:
        """One optimisation step on a batch; returns the loss terms and the LR used."""
        self.network.train()
        total, terms = training_loss(self.network, batch, self.settings.losses, self.generator, self.device,
                                     self.settings.precision, self.objective)
        if not torch.isfinite(total):
            raise SlamPriorError(f"training diverged at step {self.step}: loss is {float(total)}; lower --lr")
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.settings.grad_clip)
        lr = self.optimizer.param_groups[0]["lr"]
        self.optimizer.step()
        self.schedule.step()
        self.step += 1
        return {"loss": float(total.detach()), **terms, "lr": lr}

    def validate(self) -> dict[str, float]:
        """Mean AbsRel and δ1 of the final depth over the held-out frames (no augmentation)."""
        return depth_accuracy(self.model, self.val_data, self.device, self.settings.batch_size,
                              self.settings.precision)

    def run(self) -> dict:
        """Train until `settings.steps` (or `settings.time_limit`); return the last logged record."""
        s = self.settings
        bar = Progress(total=s.steps, initial=self.step, desc="train", unit="step", enabled=self.ranks.main)
        record, window, started = {}, [], time.perf_counter()
        done = self.step >= s.steps
        while not done:
            for batch in self._loader():
                window.append(self.train_step(batch))
                bar.update(1)
                done = self._finished(time.perf_counter() - started)
                if self.step % s.log_every == 0 or done:
                    record = {"step": self.step, "seconds": round(time.perf_counter() - started, 2),
                              **{k: float(np.mean([w[k] for w in window])) for k in window[0]}}
                    window = []
                    if self.val_data is not None and (self.step % s.val_every == 0 or done):
                        if self.ranks.main:
                            record.update(self.validate())
                            self._keep_if_best(record)
                        self._barrier()
                    self.history.append(record)
                    if self.ranks.main:
                        bar.set_postfix_str(f"loss {record['loss']:.3f}, abs_rel {record.get('abs_rel', math.nan):.3f}")
                        log.info("%s", json.dumps(record))
                if self.step % s.save_every == 0 or done:
                    self.save()
                    self._barrier()
                if done:
                    break
            self.epoch += 1
        bar.close()
        return record

    def best_abs_rel(self) -> float:
        """Lowest validation AbsRel logged so far (inf before the first validation)."""
        return min((h["abs_rel"] for h in self.history if "abs_rel" in h), default=math.inf)

    def _keep_if_best(self, record: dict) -> None:
        """Write best_model.pth when the validation in `record` (not yet in the history) beats every earlier one."""
        if record["abs_rel"] < self.best_abs_rel():
            self.out.mkdir(parents=True, exist_ok=True)
            metrics = {k: record[k] for k in ("step", "abs_rel", "delta1")}
            save_checkpoint(self.out / "best_model.pth", self.model, {**self.metadata(), "metrics": metrics})

    def _finished(self, elapsed: float) -> bool:
        """Step count reached, or the time limit passed (rank 0's clock decides for all ranks)."""
        limit = self.settings.time_limit
        out_of_time = limit is not None and elapsed > limit
        if self.ranks.world > 1:
            flag = torch.tensor(float(out_of_time and self.ranks.main), device=self.device)
            dist.broadcast(flag, src=0)
            out_of_time = bool(flag.item())
        return self.step >= self.settings.steps or out_of_time

    def _barrier(self) -> None:
        """Let the other ranks wait while rank 0 validates or saves."""
        if self.ranks.world > 1:
            dist.barrier()

    def close(self) -> None:
        if self.ranks.world > 1 and dist.is_initialized():
            dist.destroy_process_group()


def train(settings: TrainSettings, model: torch.nn.Module | None = None) -> dict:
    """Train (or resume) a run; return the last logged record."""
    trainer = Trainer(settings, model)
    try:
        return trainer.run()
    finally:
        trainer.close()
