"""Evaluation summaries, JSON, tables and PNG plots."""

import json

import pytest
from planar_drive import planar_drive as drive

from slam_prior.cpu import cpu_isa
from slam_prior.evaluation.kitti import kitti_metric, kitti_metric_pooled
from slam_prior.evaluation.odometry import evaluate_odometry
from slam_prior.evaluation.plots import plot_segment_errors, plot_top_view, top_view_axes
from slam_prior.evaluation.report import (
    format_odometry_table,
    kitti_markdown_table,
    machine_description,
    odometry_summary,
    write_json,
)

KEYS = {"t_rel", "r_rel", "n_segments", "ate_rmse", "rpe_trans", "rpe_rot", "scale", "align"}


def test_summary_json_round_trip(tmp_path):
    gt, est = drive(600, 1.0), drive(600, 1.03)
    result = evaluate_odometry(gt, est, "sim3")
    summary = odometry_summary(result)
    assert KEYS <= set(summary)
    assert summary["align"] == "sim3" and summary["scale"] == pytest.approx(1 / 1.03, rel=1e-6)
    assert summary["n_segments"] == result.kitti.n_segments > 0
    path = write_json(tmp_path / "out" / "metrics.json", summary)
    assert json.loads(path.read_text()) == summary
    table = format_odometry_table(summary)
    assert f"{summary['t_rel']:.4f}" in table and "sim3" in table and "length [m]" in table and "speed [m/s]" in table


def test_short_run_writes_null_not_nan(tmp_path):
    gt = drive(40, 1.0)
    summary = odometry_summary(evaluate_odometry(gt, gt, "none"))
    assert summary["t_rel"] is None and summary["n_segments"] == 0
    write_json(tmp_path / "m.json", summary)
    assert json.loads((tmp_path / "m.json").read_text())["r_rel"] is None
    assert "n/a" in format_odometry_table(summary)


def test_markdown_table_rows():
    a = kitti_metric(drive(400, 1.0).poses, drive(400, 1.02).poses)
    b = kitti_metric(drive(700, 1.0).poses, drive(700, 0.98).poses)
    pooled = kitti_metric_pooled([(drive(400, 1.0), drive(400, 1.02)), (drive(700, 1.0), drive(700, 0.98))])
    text = kitti_markdown_table({"00": a, "01": b}, pooled)
    lines = text.strip().splitlines()
    assert len(lines) == 2 + 3
    assert lines[2].startswith(f"| 00 | {a.t_rel:.2f} | {a.r_rel:.2f} | {a.n_segments} |")
    assert lines[-1] == f"| mean | {pooled.t_rel:.2f} | {pooled.r_rel:.2f} | {a.n_segments + b.n_segments} |"


def test_plots_are_pngs(tmp_path):
    from matplotlib.image import imread

    gt, est = drive(500, 1.0), drive(500, 1.05)
    assert top_view_axes(gt.positions) == (0, 2)  # x–z for a camera driving in the ground plane
    top = plot_top_view(gt, est, tmp_path / "plots" / "top.png", title="t")
    errors = plot_segment_errors(kitti_metric(gt, est), tmp_path / "plots" / "errors.png")
    for path in (top, errors):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = imread(path)
        assert image.shape[0] > 200 and image.shape[1] > 200
        assert image[..., :3].std() > 0.01  # something was drawn


@pytest.mark.parametrize(("flags", "isa"), [
    ({"avx2", "fma", "amx_bf16", "avx512f", "avx512_bf16"}, "AMX, AVX-512 bf16"),  # Sapphire Rapids and later
    ({"avx2", "avx512f", "avx512_bf16"}, "AVX-512 bf16"),
    ({"avx2", "avx512f"}, "AVX-512"),
    ({"avx2", "fma"}, "AVX2"),  # an AMD EPYC of the Zen 2/3 kind
])
def test_result_files_name_the_widest_vector_isa(flags, isa):
    assert cpu_isa(frozenset(flags)) == isa


def test_machine_description_names_the_isa_of_this_cpu():
    assert f"({cpu_isa()})" in machine_description()


def test_the_recorded_command_is_shell_quoted():
    from slam_prior.evaluation.report import script_command

    assert script_command("eval/bench_prior.py", ["--tiny", "stage 2=runs/a.pth", "--runs", "5"]) == \
        "python eval/bench_prior.py --tiny 'stage 2=runs/a.pth' --runs 5"
