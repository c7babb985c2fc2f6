"""Logging of the command line: levels by origin (this program against the libraries underneath) and each kind of
warning once, the repeats counted and summed up at the end, so a log file has a few lines per stage."""

from __future__ import annotations

import logging
import re
from collections import Counter

OWN_LOGGERS = ("slam_prior", "third_party_adapters")  # the rest are the libraries underneath
LOG_FORMAT = "%(levelname)s %(name)s: %(message)s"
logger = logging.getLogger(__name__)


class LevelByOrigin(logging.Filter):
    """Passes this program's records from level `own` up and other libraries' from `others` up."""

    def __init__(self, own: int, others: int):
        super().__init__()
        self.own, self.others = own, others

    def filter(self, record: logging.LogRecord) -> bool:
        own = record.name.split(".", 1)[0] in OWN_LOGGERS
        return record.levelno >= (self.own if own else self.others)


class WarningsOnce(logging.Filter):
    """Passes the first warning of each kind (its logger and message with the numbers taken out, e.g. one per
    frame) and counts the others; errors always pass."""

    def __init__(self):
        super().__init__()
        self.repeats: Counter = Counter()
        self.first: dict[tuple[str, str], str] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno != logging.WARNING or record.name == __name__:
            return True
        message = record.getMessage()
        kind = (record.name, re.sub(r"\d+(\.\d+)?", "#", message))
        if kind in self.first:
            self.repeats[kind] += 1
            return False
        self.first[kind] = message
        return True

    def summary(self) -> list[str]:
        """One line per kind of warning that repeated: how many more there were, and the first of them."""
        return [f"{n} more warning(s) like: {self.first[kind]}" for kind, n in self.repeats.items()]


_once: WarningsOnce | None = None


def configure_logging(quiet: bool = False, verbose: int = 0) -> None:
    """-q: warnings and errors only; default: also this program's info lines (a start and an end line per stage);
    -v: also its debug lines and every repeated warning; -vv: the libraries' info and debug lines too. Leaves
    a logging configured before (by a test runner, an embedding program) alone."""
    global _once
    root = logging.getLogger()
    if root.handlers:
        return
    own = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    others = logging.DEBUG if verbose > 1 and not quiet else logging.WARNING
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    handler.addFilter(LevelByOrigin(own, others))
    if not verbose:
        _once = WarningsOnce()
        handler.addFilter(_once)
    root.addHandler(handler)
    root.setLevel(min(own, others))


def log_repeated_warnings() -> None:
    """Sum up the warnings that `configure_logging` held back (call once, at the end of a command)."""
    if _once is not None:
        for line in _once.summary():
            logger.warning(line)
        _once.repeats.clear()
