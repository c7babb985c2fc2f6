"""Progress: a bar on a terminal, two log lines (start, end with count and rate) elsewhere, nothing when off."""

import io
import logging

from slam_prior.progress import Progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_file_gets_one_line_at_the_start_and_one_at_the_end(caplog):
    stream = io.StringIO()  # not a terminal
    with caplog.at_level(logging.INFO, logger="slam_prior.progress"):
        assert list(Progress(range(5), desc="slam", unit="frame", stream=stream)) == [0, 1, 2, 3, 4]
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "slam: 5 frames started"
    assert len(lines) == 2 and lines[1].startswith("slam: 5 frames in ") and lines[1].endswith("frames/s)")
    assert stream.getvalue() == ""  # no carriage-return updates


def test_a_resumed_count_says_where_it_starts_and_counts_only_this_run(caplog):
    with caplog.at_level(logging.INFO, logger="slam_prior.progress"):
        with Progress(total=10, initial=4, desc="train", unit="step", stream=io.StringIO()) as bar:
            for _ in range(6):
                bar.update(1)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0] == "train: 6 steps started (from 4)" and lines[1].startswith("train: 6 steps in ")


def test_a_terminal_gets_a_bar_and_the_log_nothing(caplog):
    stream = Terminal()
    with caplog.at_level(logging.INFO, logger="slam_prior.progress"):
        with Progress(total=3, desc="synth", unit="frame", stream=stream) as bar:
            bar.update(3)
            bar.set_postfix_str("fast")
    assert not caplog.records
    assert "synth" in stream.getvalue() and "3/3" in stream.getvalue() and "\r" in stream.getvalue()


def test_off_is_silent(caplog):
    stream = Terminal()
    with caplog.at_level(logging.INFO, logger="slam_prior.progress"):
        assert sum(Progress([1, 2], enabled=False, stream=stream)) == 3
    assert not caplog.records and stream.getvalue() == ""
