"""What a pure core says while it runs, for its host to log: ``(level, text)`` through a sink.

Cores that run on their own threads or for a node (the loop runner, the virtual hardware) take an
``EventSink``; a node passes one that writes to its ROS logger (uwarm_ros.rosutil.log_at), tests
collect the texts, and without one the text goes to Python logging under the core's name.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

EventSink = Callable[[str, str], None]  # (level "info" | "warning" | "error", text)
LEVELS = {"info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def python_logging(name: str) -> EventSink:
    """A sink writing to Python logging's logger ``name``."""
    log = logging.getLogger(name)
    return lambda level, text: log.log(LEVELS.get(level, logging.INFO), text)
