"""Trainer: learning-rate schedule, loss decrease, checkpoints, resuming, CLI and torchrun (gloo)."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from test_train_data import write_fake_shards

from slam_prior.errors import SlamPriorError
from slam_prior.prior import DepthPrior
from slam_prior.prior.checkpoint import load_checkpoint
from slam_prior.train.cli import add_arguments, settings_from_args
from slam_prior.train.cli import main as train_main
from slam_prior.train.objective import LossSettings
from slam_prior.train.trainer import (
    Trainer,
    TrainSettings,
    learning_rate_factor,
    scale_correlation,
    train,
    training_loss,
)

FAST_LOSSES = LossSettings(num_boxes=4, num_triplets=200, num_edge_pairs=50, num_plane_pairs=50)


def settings(tmp_path, **overrides):
    shards = tmp_path / "shards"
    if not shards.is_dir():
        shards.mkdir()
        write_fake_shards(shards, frames=2, clips=3)
    base = dict(shards=str(shards), out=str(tmp_path / "run"), steps=2, batch_size=1, crop=(56, 84),
                input_size=(56, 84), lr=1e-3,
                warmup=1, val_clips=1, val_every=2, log_every=1, save_every=2, losses=FAST_LOSSES)
    return TrainSettings(**{**base, **overrides})


def test_learning_rate_warms_up_then_decays():
    s = TrainSettings(shards="", out="", steps=110, warmup=10, decay_power=1.0, min_lr_ratio=0.0)
    assert [learning_rate_factor(i, s) for i in (0, 4, 9)] == pytest.approx([0.1, 0.5, 1.0])
    assert learning_rate_factor(10, s) == pytest.approx(1.0)
    assert learning_rate_factor(60, s) == pytest.approx(0.5)
    assert learning_rate_factor(110, s) == pytest.approx(0.0)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_training_steps_reduce_the_loss_on_a_fixed_batch(tmp_path, precision):
    torch.manual_seed(0)
    trainer = Trainer(settings(tmp_path, steps=100, warmup=1, precision=precision))
    batch = next(iter(trainer._loader()))
    losses = [trainer.train_step(batch)["loss"] for _ in range(8)]
    assert all(map(torch.isfinite, map(torch.tensor, losses)))
    assert losses[-1] < 0.85 * losses[0]  # measured 0.76 (fp32 and bf16); single steps are noisy
    assert trainer.step == 8
    grads = [p.grad for p in trainer.model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


def test_checkpoints_round_trip_and_resume_continues_the_step_count(tmp_path):
    s = settings(tmp_path)
    record = train(s)
    assert record["step"] == 2 and 0 < record["abs_rel"] and 0 <= record["delta1"] <= 1
    assert -1 <= record["scale_correlation"] <= 1
    out = Path(s.out)
    model, metadata = load_checkpoint(out / "model.pth", expected="tiny")
    assert metadata["cstm_mode"] == "label" and metadata["canonical_focal"] == 1000.0 and metadata["step"] == 2
    assert metadata["metrics"]["abs_rel"] == pytest.approx(record["abs_rel"])
    state = torch.load(out / "train_state.pth", weights_only=True)
    for key, value in model.state_dict().items():
        assert torch.equal(value, state["model"][key])
    assert DepthPrior.from_checkpoint(out / "model.pth").metadata["training_data"].startswith("synthetic shards")

    resumed = Trainer(settings(tmp_path, steps=3))
    assert resumed.step == 2 and resumed.epoch == 1
    for key, value in model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key])
    assert resumed.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3 * learning_rate_factor(2, resumed.settings))
    record = resumed.run()
    assert record["step"] == 3
    history = json.loads((out / "history.json").read_text())
    assert [h["step"] for h in history] == [1, 2, 3]
    assert int(resumed.optimizer.state_dict()["state"][0]["step"]) == 3


def test_resume_with_a_lower_learning_rate_follows_the_new_schedule(tmp_path):
    train(settings(tmp_path, steps=2))
    lowered = Trainer(settings(tmp_path, steps=6, lr=2e-4))
    expected = 2e-4 * learning_rate_factor(2, lowered.settings)
    assert lowered.optimizer.param_groups[0]["lr"] == pytest.approx(expected)
    lowered.run()
    assert lowered.optimizer.param_groups[0]["lr"] == pytest.approx(2e-4 * learning_rate_factor(6, lowered.settings))


def test_time_limit_stops_and_saves(tmp_path):
    record = train(settings(tmp_path, steps=50, time_limit=0.0))
    assert record["step"] == 1 and "abs_rel" in record
    assert load_checkpoint(Path(tmp_path / "run" / "model.pth"))[1]["step"] == 1


def test_resume_refuses_a_run_of_another_mode(tmp_path):
    train(settings(tmp_path, steps=1, save_every=1))
    with pytest.raises(Exception, match="label run"):
        Trainer(settings(tmp_path, steps=2, cstm_mode="image"))


def test_cli_reports_bad_arguments_in_one_line(tmp_path, capsys):
    code = train_main(["--shards", str(tmp_path), "--out", str(tmp_path / "run"), "--crop", "50", "84"])
    assert code == 2 and "multiples of 28" in capsys.readouterr().err
    code = train_main(["--shards", str(tmp_path), "--out", str(tmp_path / "run"), "--steps", "1"])
    assert code == 2 and "index.json" in capsys.readouterr().err


@pytest.mark.slow
def test_torchrun_with_two_gloo_processes(tmp_path):
    s = settings(tmp_path)
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "slam_prior.train",
               "--shards", s.shards, "--out", s.out, "--steps", "2", "--batch-size", "1", "--crop", "56", "84",
               "--val-clips", "1", "--val-every", "2", "--save-every", "2", "--log-every", "1", "--device", "cpu"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    _, metadata = load_checkpoint(Path(s.out) / "model.pth")
    assert metadata["step"] == 2


def test_cli_loss_weights_change_only_the_named_terms(tmp_path):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--shards", "s", "--out", "o", "--loss-weight", "silog=10", "--loss-weight", "vnl=0"])
    losses = settings_from_args(args).losses
    assert (losses.silog, losses.vnl, losses.rpnl) == (10.0, 0.0, LossSettings().rpnl)
    for bad in ("silog", "silog=x", "speed=1", "vnl=-1"):
        with pytest.raises(SlamPriorError, match="--loss-weight"):
            settings_from_args(parser.parse_args(["--shards", "s", "--out", "o", "--loss-weight", bad]))


def test_scale_correlation_tells_a_constant_depth_level_from_learned_scale():
    assert scale_correlation([15.0, 15.0, 15.0], [4.0, 20.0, 60.0]) == 0.0  # one depth level for every image
    assert scale_correlation([2.0, 10.0, 30.0], [4.0, 20.0, 60.0]) == pytest.approx(1.0)  # off by 2×, same ranks
    assert scale_correlation([60.0, 12.0, 4.0], [4.0, 20.0, 60.0]) == pytest.approx(-1.0)  # 240 / true
    # logs ∝ (0, 1, 2) and (0, 2, 1): covariance 1, variances 2 → 0.5
    assert scale_correlation([1.0, 2.0, 4.0], [1.0, 4.0, 2.0]) == pytest.approx(0.5)


def test_init_starts_a_new_run_from_a_checkpoint_s_weights(tmp_path):
    first = settings(tmp_path)
    train(first)
    trained, _ = load_checkpoint(Path(first.out) / "model.pth")
    tuned = Trainer(settings(tmp_path, out=str(tmp_path / "tuned"), init=str(Path(first.out) / "model.pth")))
    assert tuned.step == 0  # a new run: fresh optimiser and schedule
    for key, value in trained.state_dict().items():
        assert torch.equal(value, tuned.model.state_dict()[key])
    assert tuned.metadata()["init"].endswith("model.pth")
    fresh = Trainer(settings(tmp_path, out=str(tmp_path / "fresh")))
    assert not all(torch.equal(v, fresh.model.state_dict()[k]) for k, v in trained.state_dict().items())


def test_init_encoder_takes_the_encoder_and_leaves_the_fresh_decoder(tmp_path):
    first = settings(tmp_path)
    train(first)
    trained, _ = load_checkpoint(Path(first.out) / "model.pth")
    fresh = Trainer(settings(tmp_path, out=str(tmp_path / "fresh")))
    started = Trainer(settings(tmp_path, out=str(tmp_path / "enc"), init_encoder=str(Path(first.out) / "model.pth")))
    for key, value in started.model.state_dict().items():
        source = trained if key.startswith("encoder.") else fresh.model
        assert torch.equal(value, source.state_dict()[key]), key
    assert started.metadata()["init_encoder"].endswith("model.pth")
    with pytest.raises(SlamPriorError, match="not both"):
        Trainer(settings(tmp_path, out=str(tmp_path / "both"), init=started.metadata()["init_encoder"],
                         init_encoder=started.metadata()["init_encoder"]))


@pytest.mark.slow
def test_compiled_losses_give_the_eager_loss_and_gradients(tmp_path):
    # slow: torch.compile of the objective takes about a minute on 2 cores
    eager = Trainer(settings(tmp_path, out=str(tmp_path / "eager")))
    compiled = Trainer(settings(tmp_path, out=str(tmp_path / "compiled"), compile_losses=True))
    batch = next(iter(eager._loader()))
    results = []
    for trainer in (eager, compiled):
        trainer.model.load_state_dict(eager.model.state_dict())
        trainer.generator.manual_seed(5)
        trainer.model.zero_grad()
        total, _ = training_loss(trainer.network, batch, trainer.settings.losses, trainer.generator, trainer.device,
                                 "fp32", trainer.objective)
        total.backward()
        results.append((float(total), torch.cat([p.grad.flatten() for p in trainer.model.parameters()
                                                  if p.grad is not None])))
    assert results[1][0] == pytest.approx(results[0][0], rel=1e-4)
    # fused kernels sum in another order: the gradient agrees as a whole, not every near-zero entry to 1e-3
    assert float((results[1][1] - results[0][1]).norm()) <= 1e-3 * float(results[0][1].norm())


def test_cli_passes_the_encoder_start_and_the_compiled_losses():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    given = settings_from_args(parser.parse_args(["--shards", "s", "--out", "o", "--init-encoder", "m.pth",
                                                  "--compile-losses"]))
    assert (given.init_encoder, given.init, given.compile_losses) == ("m.pth", None, True)
    default = settings_from_args(parser.parse_args(["--shards", "s", "--out", "o"]))
    assert (default.init_encoder, default.compile_losses) == (None, False)


def test_iters_sets_the_refinement_count_of_a_fresh_or_an_initialised_network(tmp_path):
    first = settings(tmp_path)
    train(first)
    trained, _ = load_checkpoint(Path(first.out) / "model.pth")
    assert trained.config.iters == 4  # the tiny preset's
    tuned = Trainer(settings(tmp_path, out=str(tmp_path / "tuned"), init=str(Path(first.out) / "model.pth"),
                             iters=2))
    assert tuned.model.config.iters == tuned.model.decoder.config.iters == 2
    for key, value in trained.state_dict().items():  # the same weights: one update block for all iterations
        assert torch.equal(value, tuned.model.state_dict()[key])
    batch = next(iter(tuned._loader()))
    with torch.no_grad():
        outputs = tuned.model(batch["image"])
    assert len(outputs["depth_list"]) == 2
    tuned.save()
    assert load_checkpoint(tuned.out / "model.pth")[0].config.iters == 2  # the checkpoint keeps the count
    fresh = Trainer(settings(tmp_path, out=str(tmp_path / "fresh"), iters=3))
    assert fresh.model.config.iters == 3


def test_a_resumed_run_keeps_its_refinement_count_and_refuses_another(tmp_path):
    first = settings(tmp_path, iters=2)
    train(first)
    resumed = Trainer(settings(tmp_path, steps=3))  # no --iters: the run's own count, not the preset's 4
    assert resumed.step == 2 and resumed.model.config.iters == 2
    with pytest.raises(SlamPriorError, match="2 refinement iterations, not 3"):
        Trainer(settings(tmp_path, steps=3, iters=3))


def test_cli_passes_the_refinement_count():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert settings_from_args(parser.parse_args(["--shards", "s", "--out", "o", "--iters", "2"])).iters == 2
    assert settings_from_args(parser.parse_args(["--shards", "s", "--out", "o"])).iters is None
    with pytest.raises(SlamPriorError, match="--iters"):
        settings_from_args(parser.parse_args(["--shards", "s", "--out", "o", "--iters", "0"]))
