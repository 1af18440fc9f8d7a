"""A file generated from the code (docs/parameters.md, the pool layout): written, or checked in step."""

from __future__ import annotations

import sys
from pathlib import Path


def write_or_check(path: Path, text: str, check: bool, command: str) -> int:
    """``check``: 1 (and say how to regenerate) if ``path`` differs from ``text``; else write it. 0 otherwise."""
    if check:
        if not path.is_file() or path.read_text() != text:
            print(f"{path} is out of date: run `{command}`", file=sys.stderr)
            return 1
        return 0
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    print(f"wrote {path}")
    return 0
