"""The live bridge's operator token, without ROS: a secret the host running live_node holds.

    uwarm live-token              print it (made on first use)
    uwarm live-token --rotate     a new one; the old one stops working at once
    uwarm live-token --path       where it is kept

The token is made on this host the first time live_node starts with operating on (or by
``uwarm live-token``), and kept outside the repository: ``$UWARM_LIVE_TOKEN_FILE`` if set (tests),
else ``$XDG_CONFIG_HOME/uwarm/live_token``, else ``~/.config/uwarm/live_token`` (live_node's
``token_file`` parameter overrides both). The file is made owner-only (0600, its directory 0700),
and refused when it is not: readable or writable by anyone but its owner, owned by another user, a
symlink, or in a directory others may write to without the sticky bit. A token is compared with
``hmac.compare_digest``; it is never logged.
"""

from __future__ import annotations

import argparse
import hmac
import os
import secrets
import stat
import sys
from collections.abc import Mapping
from pathlib import Path

from uwarm_core.config import ConfigError

ENV_FILE = "UWARM_LIVE_TOKEN_FILE"
TOKEN_BYTES = 32  # 256 bits of secrets.token_urlsafe: 43 characters to paste
FILE_MODE, DIR_MODE = 0o600, 0o700


class TokenError(ConfigError):
    """A private file (the token, a TLS key) cannot be used; the message names the file and the fix."""


def token_path(configured: str = "", environ: Mapping[str, str] = os.environ) -> Path:
    """Where the token is kept: ``configured`` (live_node's token_file), ``$UWARM_LIVE_TOKEN_FILE``,
    ``$XDG_CONFIG_HOME/uwarm/live_token``, then ``~/.config/uwarm/live_token``."""
    if configured:
        return Path(configured).expanduser()
    if environ.get(ENV_FILE):
        return Path(environ[ENV_FILE]).expanduser()
    base = environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "uwarm" / "live_token"


def _check_dir(path: Path, what: str = "the live token") -> None:
    st = path.stat()
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not st.st_mode & stat.S_ISVTX:
        raise TokenError(f"{path}: the directory of {what} is writable by others (mode "
                         f"{stat.S_IMODE(st.st_mode):04o}), so anyone could replace it: chmod 700 {path}")


def check_private(path: Path, st: os.stat_result, what: str = "the live token") -> None:
    """Refuse ``path`` (its ``st``) unless it is a regular file of this user's, owner-only."""
    if not stat.S_ISREG(st.st_mode):
        raise TokenError(f"{path}: {what} must be a regular file")
    if st.st_uid != os.getuid():
        raise TokenError(f"{path}: {what} belongs to uid {st.st_uid}, not to this user ({os.getuid()}): "
                         f"make it yours (chown) or remove it")
    if mode := stat.S_IMODE(st.st_mode) & 0o077:
        raise TokenError(f"{path}: {what} is open to others (mode {stat.S_IMODE(st.st_mode):04o}, "
                         f"{mode:03o} for group/others): chmod 600 {path}")


def read_private(path: Path, what: str = "the live token") -> bytes:
    """The bytes of an owner-only file (``check_private``), checked on the open file itself."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        raise  # not there: the caller may make it
    except OSError as exc:
        raise TokenError(f"{path}: cannot open {what}: {exc.strerror} (a symlink is refused)") from exc
    with os.fdopen(fd, "rb") as f:
        check_private(path, os.fstat(f.fileno()), what)
        _check_dir(path.parent, what)
        return f.read()


def read_token(path: Path) -> str:
    """The token in ``path`` (FileNotFoundError if there is none; TokenError if it is unusable)."""
    token = read_private(path).decode("utf-8", errors="replace").strip()
    if not token:
        raise TokenError(f"{path}: the live token file is empty: uwarm live-token --rotate")
    return token


def _write(path: Path, token: str) -> None:
    """``token`` into ``path`` through a new owner-only file renamed over it (never a wider moment)."""
    path.parent.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    _check_dir(path.parent)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, FILE_MODE)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(token + "\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def new_token() -> str:
    return secrets.token_urlsafe(TOKEN_BYTES)


def load_or_create(path: Path) -> tuple[str, bool]:
    """The token in ``path``, made there first if there is none: (token, made now)."""
    try:
        return read_token(path), False
    except FileNotFoundError:
        token = new_token()
        _write(path, token)
        return token, True


def rotate(path: Path) -> str:
    token = new_token()
    _write(path, token)
    return token


def matches(given: object, expected: str) -> bool:
    """The client's ``given`` token is ``expected`` (constant time; anything but a string: no)."""
    return isinstance(given, str) and hmac.compare_digest(given.encode(), expected.encode())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uwarm live-token", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rotate", action="store_true", help="make a new token (the old one stops working)")
    parser.add_argument("--path", action="store_true", help="print where the token is kept, not the token")
    parser.add_argument("--file", default="", help="the token file (default: as live_node finds it)")
    ns = parser.parse_args(argv)
    path = token_path(ns.file)
    if ns.path:
        print(path)
        return 0
    try:
        if ns.rotate:
            token, made = rotate(path), True
        else:
            token, made = load_or_create(path)
    except (TokenError, OSError) as exc:
        print(f"uwarm live-token: {exc}", file=sys.stderr)
        return 1
    if made:
        print(f"uwarm live-token: a new token in {path} (0600)", file=sys.stderr)
    print(token)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
