"""What a pure core says while it runs, for its host to log: ``(level, text)`` through a sink.

Cores that run on their own threads or for a node (the loop runner, the virtual hardware) take an
``EventSink``; a node passes one that writes to its ROS logger (uwarm_ros.rosutil.log_at), tests
collect the texts, and without one the text goes to Python logging under the core's name.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable

EventSink = Callable[[str, str], None]  # (level "info" | "warning" | "error", text)
LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def python_logging(name: str) -> EventSink:
    """A sink writing to Python logging's logger ``name``."""
    log = logging.getLogger(name)
    return lambda level, text: log.log(LEVELS.get(level, logging.INFO), text)


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


class Throttle:
    """A repeating message at most once per ``interval_s``: the first at once, then the newest with
    the count held back since. Texts that differ only in their numbers are one message (a limit
    reported every period at a new position)."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: dict[str, tuple[float, int]] = {}  # message -> (time said, held back since)

    def say(self, text: str, now: float) -> str | None:
        """The text to log now, or None (held back)."""
        key = _NUMBER.sub("#", text)
        said = self._last.get(key)
        if said is not None and now - said[0] < self.interval_s:
            self._last[key] = (said[0], said[1] + 1)
            return None
        self._last[key] = (now, 0)
        held = said[1] if said is not None else 0
        return f"{text} (and {held} more like it in the last {now - said[0]:.1f} s)" if held else text
