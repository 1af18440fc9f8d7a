"""One graph per ROS domain on a host (uwarm_tools.graph_claim), through the launcher and DDS."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile

import pytest
from support import LaunchOutput, short_scenario_workspace


def _launch(*args: str, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "uwarm_tools.cli", "launch", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, stdin=subprocess.DEVNULL)


@pytest.mark.timeout(240)
def test_a_second_graph_on_the_domain_is_refused_and_the_first_runs_as_alone(ros_workspace, domain, tmp_path):
    """A second `uwarm launch` on a domain whose graph is running (what a second terminal at the pool
    gives by default) starts no node: refused, naming the holder and what to do, while the first
    graph's lockstep run is the offline loop's to rounding (a second plant's states, /clock or arming
    would show at once); once the first graph is down, the domain is free again."""
    from uwarm_lab.offline import run_scenario
    from uwarm_tools.graph_claim import claim_domain, release
    from uwarm_tools.profile import load_profile
    from uwarm_tools.report import write_report

    root = short_scenario_workspace(tmp_path, "claim", 8.0)
    env = {**os.environ, "UWARM_ROOT": str(root)}
    run_dir = tmp_path / "bags" / "first"
    first = _launch("sim", "--engage", "--arg", "scenario=claim", "--arg", "run=first", "--arg", f"run_dir={run_dir}",
                    env=env)
    out = LaunchOutput(first)
    try:
        assert out.wait(r"engage: waiting for the graph", 60), out.text()[-3000:]  # every node started
        second = subprocess.run([sys.executable, "-m", "uwarm_tools.cli", "launch", "sim", "--engage",
                                 "--arg", "scenario=claim", "--arg", "run=second",
                                 "--arg", f"run_dir={tmp_path / 'bags' / 'second'}"],
                                capture_output=True, text=True, env=env, timeout=60)
        assert second.returncode == 2, second.stdout[-2000:] + second.stderr[-2000:]
        said = second.stderr
        assert f"the plant of ROS domain {domain} is in use" in said, said
        assert f"uwarm launch sim (pid {first.pid}, run 'first'" in said and "ROS_DOMAIN_ID=" in said, said
        assert "started" not in second.stdout and not (tmp_path / "bags" / "second").exists(), second.stdout
        with contextlib.suppress(subprocess.TimeoutExpired):
            first.wait(timeout=120)  # the 8 s scenario's end stops it
    finally:
        if first.poll() is None:
            first.kill()
    log = out.text()
    assert first.returncode == 0, log[-4000:]
    report = write_report(run_dir / "first.mcap", run_dir)
    offline = run_scenario(root / "config", "claim")
    for i, j in enumerate(("joint1", "joint2")):
        assert report["rmse_rad"][j] == pytest.approx(offline.rmse()[i], rel=1e-9, abs=1e-12), report["rmse_rad"]
    part = load_profile("sim", {"run": "x", "run_dir": str(tmp_path / "x")})
    release(claim_domain(part, {"ROS_DOMAIN_ID": str(domain)}))  # the first launch's claims are gone with it


def test_the_two_parts_of_a_split_graph_claim_apart_and_a_whole_graph_beside_them_is_refused(tmp_path, monkeypatch):
    """The parts `--only sim_node` and `--without sim_node` (two hosts, or one host in two namespaces) start
    other nodes and one plant between them: both claim the domain; a whole graph beside them is refused
    by its first shared name, the plant, and nothing of it stays claimed."""
    from uwarm_core.host_locks import ResourceBusyError
    from uwarm_tools.graph_claim import claim_domain, release
    from uwarm_tools.profile import load_profile

    monkeypatch.setenv("TMPDIR", str(tmp_path))  # this test's own runtime directory (uwarm_core.paths)
    monkeypatch.setattr(tempfile, "tempdir", None)
    env = {"ROS_DOMAIN_ID": "7"}
    whole = load_profile("sim", {"run": "w", "run_dir": str(tmp_path / "w")})
    plant = [n.name for n in whole.nodes if n.plant]
    assert plant == ["sim_node"], whole.nodes
    hardware, control = whole.part(plant, []), whole.part([], plant)
    a, b = claim_domain(hardware, env), claim_domain(control, env)
    assert len(a) == 2 and len(b) == len(whole.nodes) - 1  # the plant's claim and its node; the rest
    with pytest.raises(ResourceBusyError, match=r"the plant of ROS domain 7 is in use: .* \[uwarm launch sim \(pid "):
        claim_domain(whole, env)
    release(a)
    with pytest.raises(ResourceBusyError, match=r"node /\w+ on ROS domain 7 is in use"):
        claim_domain(whole, env)  # the plant is free, the control part's names are not
    release(b)
    release(claim_domain(whole, env))  # nothing of the refused claims was left behind
    release(claim_domain(whole, {"ROS_DOMAIN_ID": "8"}))  # another domain is another graph
