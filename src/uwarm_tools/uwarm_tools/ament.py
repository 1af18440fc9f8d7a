"""Resolve executables the way ``ros2 run`` does: ament index -> package prefix -> lib/PKG/EXE."""

from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


class ResolveError(LookupError):
    """Unknown package or executable; the message lists what exists."""


# Executables that live in another package than one might look in, said by name (the virtual hardware
# is a package of its own: docs/architecture.md).
MOVED = {("uwarm_driver", "virtual_hw_node"): "uwarm_virtual"}


def package_executables(package: str) -> list[str]:
    """Executables a package installs under ``<prefix>/lib/<package>``."""
    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise ResolveError(f"package '{package}' not found in the ament index "
                           f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}); "
                           "run `make setup` and `source scripts/env.sh`") from exc
    libdir = prefix / "lib" / package
    if not libdir.is_dir():
        return []
    return sorted(p.name for p in libdir.iterdir() if p.is_file() and os.access(p, os.X_OK))


def resolve_executable(package: str, executable: str) -> Path:
    """Absolute path of ``executable`` of ``package``, as ``ros2 run`` finds it."""
    available = package_executables(package)
    if executable not in available:
        moved = MOVED.get((package, executable))
        raise ResolveError(f"package '{package}' has no executable '{executable}'"
                           + (f": it moved to package '{moved}' (uwarm run {moved} {executable})" if moved else "")
                           + f"; available: {', '.join(available) or 'none'}")
    return Path(get_package_prefix(package)) / "lib" / package / executable
