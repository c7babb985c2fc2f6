import subprocess
import sys

import numpy as np
import pytest

from slam_prior.cli import COMMANDS, main
from slam_prior.io.images import write_rgb


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert set(COMMANDS) == {"run", "info", "depth", "eval", "synth", "train", "export_onnx", "droid"}
    for name in COMMANDS:
        assert f"    {name.replace('_', '-')} " in out


def test_bad_input_is_one_line_and_exit_code_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "slam_prior.cli", "run", str(tmp_path / "nope")],
                            capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "nope" in lines[0] and "no such file or folder" in lines[0]


@pytest.mark.parametrize("size", ["100x300", "308", "axb", "0x532"])
def test_a_prior_size_that_is_not_two_multiples_of_28_is_refused_in_one_line(tmp_path, capsys, size):
    write_rgb(tmp_path / "0.png", np.zeros((20, 30, 3), np.uint8))
    for command in (["run", str(tmp_path), "--fx", "25"], ["depth", str(tmp_path / "0.png"), "--prior", "tiny-synth"]):
        with pytest.raises(SystemExit) as stop:
            main([*command, "--prior-size", size])
        assert stop.value.code == 2
        assert "--prior-size" in capsys.readouterr().err


def test_run_reports_what_it_found(tmp_path, capsys):
    for i in range(3):
        write_rgb(tmp_path / f"{i}.png", np.zeros((20, 30, 3), np.uint8))
    assert main(["run", str(tmp_path), "--fx", "25"]) == 0
    out = capsys.readouterr().out
    assert "3 frames of 30×20" in out and "fx=25.00" in out


def test_run_without_intrinsics_names_the_fix(tmp_path, capsys):
    write_rgb(tmp_path / "0.png", np.zeros((20, 30, 3), np.uint8))
    assert main(["run", str(tmp_path)]) == 2
    assert "--fx" in capsys.readouterr().err


def test_run_takes_ground_truth_poses_for_a_folder(tmp_path, capsys):
    folder = tmp_path / "drive"
    folder.mkdir()
    for i in range(3):
        write_rgb(folder / f"{i}.png", np.zeros((20, 30, 3), np.uint8))
    poses = tmp_path / "oxts_poses.txt"
    poses.write_text("".join(f"1 0 0 0 0 1 0 0 0 0 1 {i}\n" for i in range(3)))
    assert main(["run", str(folder), "--fx", "25"]) == 0
    assert "ground truth: none" in capsys.readouterr().out
    assert main(["run", str(folder), "--fx", "25", "--gt", str(poses)]) == 0
    assert "ground truth: gt_pose" in capsys.readouterr().out
    assert main(["run", str(folder), "--fx", "25", "--gt", str(tmp_path / "missing.txt")]) == 2
    assert "ground-truth file not found" in capsys.readouterr().err


def test_gt_is_refused_for_sequences_with_their_own_ground_truth(tmp_path, capsys):
    (tmp_path / "rgb.txt").write_text("0.0 rgb/0.png\n")
    assert main(["run", str(tmp_path), "--gt", str(tmp_path / "poses.txt")]) == 2
    assert "--gt is for image folders, videos and ROS recordings" in capsys.readouterr().err
