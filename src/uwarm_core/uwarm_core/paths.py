"""Where uwarm's files are, one way for every package: the config tree and each package's share.

- ``config_dir()``: ``$UWARM_ROOT/config`` when set (``scripts/env.sh`` sets it; a wrong one is an
  error, never a silent fallback to another tree), else the source tree this package came from,
  else the copy uwarm_tools installs under its share (a deployed rig without sources).
- ``package_file(package, path)``: a data file a package installs under share/ (the driver's EDS),
  else the same path in the source tree.
- ``runtime_dir()``: this user's directory for a running graph's host-side endpoints (the virtual
  box's pty link, the virtual hardware's locks): under the temporary directory, one per user.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .config import ConfigError

_SOURCE_ROOT = Path(__file__).resolve().parents[3]  # src/uwarm_core/uwarm_core/paths.py -> the repository


def _share(package: str) -> Path | None:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # a pure environment without the ament index: the source tree only
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError):
        return None


def config_dir() -> Path:
    """The params files, scenarios, profiles and DDS profiles (see the module doc for the order)."""
    env = os.environ.get("UWARM_ROOT")
    if env:
        if not (Path(env) / "config").is_dir():
            raise ConfigError(f"UWARM_ROOT={env}: no config directory {Path(env) / 'config'}")
        return Path(env) / "config"
    if (_SOURCE_ROOT / "config" / "profiles").is_dir():
        return _SOURCE_ROOT / "config"
    share = _share("uwarm_tools")
    if share is not None and (share / "config").is_dir():
        return share / "config"
    raise ConfigError("cannot find the uwarm config directory: set UWARM_ROOT to the repository")


def package_file(package: str, relative: str) -> Path:
    """``share/<package>/<relative>`` if installed there, else ``src/<package>/<relative>``."""
    share = _share(package)
    if share is not None and (share / relative).is_file():
        return share / relative
    path = _SOURCE_ROOT / "src" / package / relative
    if not path.is_file():
        raise ConfigError(f"{package} file {relative} not found (installed share or {path})")
    return path


def runtime_dir() -> Path:
    """``$TMPDIR/uwarm-<uid>`` (not created here): per user, so one user's links and locks are not another's."""
    return Path(tempfile.gettempdir()) / f"uwarm-{os.getuid()}"
