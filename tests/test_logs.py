"""Logging of the command line (slam_prior/logs.py): levels by origin, each kind of warning once, -q / -v."""

import logging
import subprocess
import sys

from slam_prior.logs import LevelByOrigin, WarningsOnce


def record(name: str, level: int, message: str, *args) -> logging.LogRecord:
    return logging.LogRecord(name, level, __file__, 1, message, args, None)


def test_this_programs_info_passes_and_the_libraries_info_does_not():
    levels = LevelByOrigin(own=logging.INFO, others=logging.WARNING)
    assert levels.filter(record("slam_prior.pipeline", logging.INFO, "map: fused"))
    assert not levels.filter(record("numexpr.utils", logging.INFO, "NumExpr defaulting to 2 threads."))
    assert levels.filter(record("numexpr.utils", logging.WARNING, "something"))


def test_a_warning_per_frame_passes_once_and_the_rest_are_counted():
    once = WarningsOnce()
    passed = [once.filter(record("slam_prior.slam.filler", logging.WARNING, "frame %d: refinement failed", i))
              for i in range(5)]
    passed += [once.filter(record("slam_prior.x", logging.WARNING, f"frame {i}: other")) for i in range(2)]
    assert passed == [True, False, False, False, False, True, False]
    assert once.filter(record("slam_prior.x", logging.ERROR, "frame 3: other"))  # errors always pass
    assert once.summary() == ["4 more warning(s) like: frame 0: refinement failed",
                              "1 more warning(s) like: frame 0: other"]


SCRIPT = """
import logging, sys
from slam_prior.logs import configure_logging, log_repeated_warnings
configure_logging(quiet=sys.argv[1] == "q", verbose=int(sys.argv[2]))
for i in range(3):
    logging.getLogger("slam_prior.slam").warning("frame %d: lost", i)
logging.getLogger("slam_prior.pipeline").info("stage done")
logging.getLogger("slam_prior.pipeline").debug("detail")
logging.getLogger("numexpr").info("library info")
log_repeated_warnings()
"""


def log_of(quiet: bool, verbose: int) -> str:
    done = subprocess.run([sys.executable, "-c", SCRIPT, "q" if quiet else "-", str(verbose)],
                          capture_output=True, text=True, timeout=60, check=True)
    return done.stderr


def test_quiet_default_and_verbose_levels():
    quiet, default, verbose, very = log_of(True, 0), log_of(False, 0), log_of(False, 1), log_of(False, 2)
    assert "stage done" not in quiet and quiet.count("frame") == 2  # the first warning and the summary
    assert "2 more warning(s) like: frame 0: lost" in quiet
    assert "stage done" in default and "detail" not in default and "library info" not in default
    assert "detail" in verbose and verbose.count("lost") == 3 and "library info" not in verbose
    assert "library info" in very
