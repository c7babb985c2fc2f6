"""Progress of long work: a tqdm bar on a terminal; in a log file or a pipe, one line when a stage starts
and one when it ends, with its count, time and rate (a bar's carriage-return updates would fill a log)."""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterable, Iterator

from tqdm import tqdm

logger = logging.getLogger(__name__)


def on_terminal(stream=None) -> bool:
    """Whether `stream` (default stderr, where tqdm draws) is an interactive terminal."""
    stream = sys.stderr if stream is None else stream
    return bool(getattr(stream, "isatty", lambda: False)())


class Progress:
    """`Progress(iterable, desc=..., unit=...)` to iterate, or `with Progress(total=N, ...) as bar:
    bar.update(1)`. Off (`enabled=False`): silent. `stream` is where a terminal bar would draw."""

    def __init__(self, iterable: Iterable | None = None, total: int | None = None, desc: str = "",
                 unit: str = "it", enabled: bool = True, stream=None, initial: int = 0):
        self.iterable, self.desc, self.unit, self.enabled = iterable, desc, unit, enabled
        self.total = total if total is not None or iterable is None else _length(iterable)
        self.count, self._closed = 0, False  # count: done since the start
        self._bar = None
        if enabled and on_terminal(stream):
            self._bar = tqdm(total=self.total, initial=initial, desc=desc, unit=unit, file=stream)
        elif enabled:
            size = "" if self.total is None else f" {self.total - initial} {unit}s"
            logger.info("%s:%s started%s", desc, size, f" (from {initial})" if initial else "")
        self._start = time.perf_counter()

    def update(self, n: int = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)

    def set_postfix_str(self, text: str) -> None:
        if self._bar is not None:
            self._bar.set_postfix_str(text)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            seconds = time.perf_counter() - self._start
            rate = self.count / seconds if seconds > 0 else float("inf")
            logger.info("%s: %d %ss in %.1f s (%.1f %ss/s)", self.desc, self.count, self.unit, seconds, rate,
                        self.unit)

    def __iter__(self) -> Iterator:
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _length(iterable) -> int | None:
    try:
        return len(iterable)
    except TypeError:
        return None
