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
    assert set(COMMANDS) == {"run", "depth", "eval", "synth", "train", "export_onnx", "droid"}
    for name in COMMANDS:
        assert f"    {name.replace('_', '-')} " in out


def test_bad_input_is_one_line_and_exit_code_2(tmp_path):
    result = subprocess.run([sys.executable, "-m", "slam_prior.cli", "run", str(tmp_path / "nope")],
                            capture_output=True, text=True)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr
    assert "nope" in lines[0] and "no such file or folder" in lines[0]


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
