"""Who may operate through the live bridge, without ROS: the host's operator token (uwarm_tools.live_token),
its file's permissions, and the requests that need it (uwarm_tools.live). The bridge itself, with an npm
client, is tests/test_live.py."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from uwarm_tools.live_token import TokenError

from uwarm_tools import live, live_token


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_the_token_is_made_owner_only_and_kept(tmp_path):
    path = tmp_path / "cfg" / "uwarm" / "live_token"
    old = os.umask(0)  # a permissive umask must not widen the file or its directory
    try:
        token, made = live_token.load_or_create(path)
    finally:
        os.umask(old)
    assert made and _mode(path) == 0o600 and _mode(path.parent) == 0o700
    assert len(token) >= 40 and path.read_text().strip() == token
    assert live_token.load_or_create(path) == (token, False)  # made once, then read
    rotated = live_token.rotate(path)
    assert rotated != token and live_token.read_token(path) == rotated and _mode(path) == 0o600
    assert [p.name for p in path.parent.iterdir()] == ["live_token"]  # no temporary file left


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660])
def test_a_token_open_to_others_is_refused_naming_the_file_and_the_fix(tmp_path, mode):
    path = tmp_path / "live_token"
    live_token.load_or_create(path)
    path.chmod(mode)
    with pytest.raises(TokenError) as err:
        live_token.read_token(path)
    assert str(path) in str(err.value) and f"mode {mode:04o}" in str(err.value)
    assert f"chmod 600 {path}" in str(err.value)
    with pytest.raises(TokenError):  # and the bridge does not make a new one over it
        live_token.load_or_create(path)


def test_a_token_others_may_replace_or_a_symlink_is_refused(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    path = shared / "live_token"
    live_token.load_or_create(path)
    shared.chmod(0o777)  # anyone may swap the file (no sticky bit)
    with pytest.raises(TokenError, match=rf"chmod 700 {shared}"):
        live_token.read_token(path)
    shared.chmod(0o700)
    link = tmp_path / "link"
    link.symlink_to(path)
    with pytest.raises(TokenError, match="symlink"):
        live_token.read_token(link)
    path.write_text("\n")
    with pytest.raises(TokenError, match="empty"):
        live_token.read_token(path)


def test_where_the_token_is_kept():
    env = {"XDG_CONFIG_HOME": "/x/cfg"}
    assert live_token.token_path("", env) == Path("/x/cfg/uwarm/live_token")
    assert live_token.token_path("", {}) == Path.home() / ".config" / "uwarm" / "live_token"
    assert live_token.token_path("", {**env, live_token.ENV_FILE: "/t/tok"}) == Path("/t/tok")
    assert live_token.token_path("/p/tok", {**env, live_token.ENV_FILE: "/t/tok"}) == Path("/p/tok")


def test_the_cli_prints_and_rotates_the_token(tmp_path, capsys):
    path = tmp_path / "live_token"
    assert live_token.main(["--file", str(path)]) == 0
    first = capsys.readouterr()
    assert f"a new token in {path}" in first.err and first.out.strip() == live_token.read_token(path)
    assert live_token.main(["--file", str(path)]) == 0
    assert capsys.readouterr().out == first.out
    assert live_token.main(["--file", str(path), "--rotate"]) == 0
    assert capsys.readouterr().out not in ("", first.out)
    assert live_token.main(["--file", str(path), "--path"]) == 0 and capsys.readouterr().out.strip() == str(path)
    path.chmod(0o644)
    assert live_token.main(["--file", str(path)]) == 1
    assert f"chmod 600 {path}" in capsys.readouterr().err


def test_operator_commands_need_the_token_and_a_stop_does_not():
    by = {s.command: s for s in live.SERVICES}
    assert {c for c, s in by.items() if s.needs_token} == {"arm", "start", "hold", "reset-faults"}
    assert not by["disarm"].needs_token  # a stop never waits for a secret the person at the pool may not have
    token = live_token.new_token()
    for command in ("arm", "start", "hold", "reset-faults"):
        spec = by[command]
        assert live.request_schema(spec)["required"] == [live.TOKEN_FIELD]
        assert "has no 'token'" in live.token_refusal(spec, {}, token)
        assert "has no 'token'" in live.token_refusal(spec, {"token": ""}, token)
        assert "wrong 'token'" in live.token_refusal(spec, {"token": token[:-1]}, token)
        assert "wrong 'token'" in live.token_refusal(spec, {"token": 42}, token)
        assert live.token_refusal(spec, live.parse_request(spec, f'{{"token": "{token}"}}'.encode()), token) is None
    assert live.token_refusal(by["disarm"], {}, token) is None
    assert live.request_schema(by["disarm"])["required"] == []
    for text in (live.token_refusal(by["arm"], {"token": "guess"}, token), live.TOKEN_HELP):
        assert token not in text and "uwarm live-token" in text  # the refusal says where to get it, never what it is
    assert live_token.matches(token, token) and not live_token.matches(None, token)


def test_a_tls_key_open_to_others_is_refused(tmp_path):
    key = tmp_path / "key.pem"
    key.write_text("-----BEGIN PRIVATE KEY-----\n")
    key.chmod(0o644)
    with pytest.raises(TokenError, match=rf"the TLS key is open to others .*chmod 600 {key}"):
        live_token.read_private(key, "the TLS key")
    key.chmod(0o600)
    assert live_token.read_private(key, "the TLS key").startswith(b"-----BEGIN")
