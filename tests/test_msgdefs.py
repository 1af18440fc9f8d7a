"""msgdefs: complete ros2msg definitions in the rosbag2 layout, found through AMENT_PREFIX_PATH."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from mcap_ros2._dynamic import generate_dynamic
from rosbags.typesys import get_types_from_msg
from uwarm_tools.bag import msgdefs

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"
SEP = "=" * 80


@pytest.fixture
def prefixes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """AMENT_PREFIX_PATH = a prefix with uwarm_msgs (from src/, so no build is needed) + the venv."""
    share = tmp_path / "prefix" / "share"
    share.mkdir(parents=True)
    (share / "uwarm_msgs").symlink_to(ROOT / "src" / "uwarm_msgs")
    found = [tmp_path / "prefix", VENV]
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(str(p) for p in found))
    return found


def msg_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.startswith("MSG: ")]


def test_joint_state_has_header_and_time(prefixes: list[Path]) -> None:
    text = msgdefs.full_text("sensor_msgs/msg/JointState")
    own = (VENV / "share/sensor_msgs/msg/JointState.msg").read_text()
    header = (VENV / "share/std_msgs/msg/Header.msg").read_text()
    time = (VENV / "share/builtin_interfaces/msg/Time.msg").read_text()
    # rosbag2's exact layout: own text, then "\n" + 80 '=' + "\nMSG: name\n" + text per dependency.
    expected = f"{own}\n{SEP}\nMSG: std_msgs/Header\n{header}\n{SEP}\nMSG: builtin_interfaces/Time\n{time}"
    assert text == expected
    assert msgdefs.full_text("sensor_msgs/JointState") == text  # short form accepted


def test_definitions_parse_in_both_readers(prefixes: list[Path]) -> None:
    for name in ("sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped", "rcl_interfaces/msg/Log"):
        text = msgdefs.full_text(name)
        assert name in generate_dynamic(name, text)
        assert name in get_types_from_msg(text, name)


@pytest.mark.parametrize("name", ["JointTorqueCommand", "JointReference", "AdrcState", "SimGroundTruth"])
def test_uwarm_msgs_resolve(prefixes: list[Path], name: str) -> None:
    text = msgdefs.full_text(f"uwarm_msgs/msg/{name}")
    assert text.startswith((ROOT / f"src/uwarm_msgs/msg/{name}.msg").read_text())
    assert msg_lines(text) == ["MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    decoders = generate_dynamic(f"uwarm_msgs/msg/{name}", text)
    assert f"uwarm_msgs/msg/{name}" in decoders


def test_missing_type_is_a_clear_error(prefixes: list[Path]) -> None:
    with pytest.raises(msgdefs.MessageNotFoundError, match=r"no_such_msgs/msg/Nope.*looked in") as info:
        msgdefs.full_text("no_such_msgs/msg/Nope")
    assert info.value.type_name == "no_such_msgs/msg/Nope"
    assert isinstance(info.value, LookupError)
    with pytest.raises(msgdefs.InvalidTypeNameError):
        msgdefs.full_text("not a type")
    with pytest.raises(msgdefs.InvalidTypeNameError):
        msgdefs.full_text("pkg/srv/Thing")  # services are not messages


def test_empty_ament_prefix_path(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("AMENT_PREFIX_PATH", "")
    with pytest.raises(msgdefs.MessageNotFoundError, match="AMENT_PREFIX_PATH is empty"):
        msgdefs.find_msg_file("std_msgs/msg/Header")


def _write_pkg(prefix: Path, pkg: str, files: dict[str, str]) -> None:
    d = prefix / "share" / pkg / "msg"
    d.mkdir(parents=True)
    for name, text in files.items():
        (d / f"{name}.msg").write_text(text)


def test_syntax_cases(tmp_path: Path) -> None:
    root = (
        "# comment naming fake/Type and Other\n"
        "uint8 MODE_A=1\n"
        "string NAME_C=\"a # b\"\n"
        "string<=10 label\n"
        "string<=5[<=3] tags\n"
        "wstring wide\n"
        "Inner[2] inners\n"
        "Inner[] more   # relative name, same package\n"
        "testpkg/Other other\n"
        "Header header\n"
        "int32[4] fixed # trailing comment Foo/Bar\n"
        "float64 gain 1.5\n"
    )
    _write_pkg(tmp_path, "testpkg", {
        "Root": root,
        "Inner": "float64 x\nOther o\n",
        "Other": "builtin_interfaces/Time t\n",
    })
    found = [tmp_path, VENV]
    assert msgdefs.dependencies(root, "testpkg") == ["std_msgs/Header", "testpkg/Inner", "testpkg/Other"]
    text = msgdefs.full_text("testpkg/msg/Root", found)
    # depth first, each once, a message's dependencies in sorted order (rosbag2's std::set)
    assert msg_lines(text) == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: testpkg/Inner",
        "MSG: testpkg/Other",
    ]
    assert text.startswith(root)
    assert text.count(SEP) == 4


def test_missing_dependency_names_the_needer(tmp_path: Path) -> None:
    _write_pkg(tmp_path, "brokenpkg", {"Top": "brokenpkg/Gone g\n"})
    needer = r"brokenpkg/msg/Gone \(needed by brokenpkg/msg/Top\)"
    with pytest.raises(msgdefs.MessageNotFoundError, match=needer):
        msgdefs.full_text("brokenpkg/msg/Top", [tmp_path, VENV])


def test_overlay_order(tmp_path: Path) -> None:
    _write_pkg(tmp_path / "a", "ovl", {"T": "int8 a\n"})
    _write_pkg(tmp_path / "b", "ovl", {"T": "int8 b\n"})
    assert msgdefs.full_text("ovl/T", [tmp_path / "a", tmp_path / "b"]) == "int8 a\n"
    assert msgdefs.normalize_type_name("ovl/T") == "ovl/msg/T"
