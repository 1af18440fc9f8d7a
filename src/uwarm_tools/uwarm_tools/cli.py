"""``uwarm``: the front door for users without the ``ros2`` command line.

    uwarm launch PROFILE [--duration S] [--arg KEY=VALUE ...]   start a node graph
                 [--set NODE.KEY=VALUE ...]                     any declared parameter of a node
                 [--only NODE,... | --without NODE,...]         (or this host's part of it)
    uwarm run PKG EXE [args...]                                 what `ros2 run` does
    uwarm report BAG... [--out DIR]                             tables, figures, report.md from bags
    uwarm bag info BAG | bag recover BAG [--out PATH]           what a bag holds; a crashed bag made whole
    uwarm identify BAG... [--out FILE]                          the arm's parameters from excitation runs
    uwarm demo [--scenario NAME] [--controllers a,b]            lockstep runs per controller + one report
    uwarm controllers                                           every registered controller: file, tuning, what
    uwarm arm | disarm [--off] | hold | start | reset-faults    operate a running graph (uwarm_tools.operate)
    uwarm param list|get|set|describe NODE [KEY [VALUE]]        a running node's parameters (its services)
    uwarm params [--check]                                      docs/parameters.md from the declarations
    uwarm live-token [--rotate | --path]                        the live bridge's operator token on this host
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from uwarm_core.config import ConfigError
from uwarm_core.host_locks import ResourceBusyError

from .ament import ResolveError, resolve_executable
from .operate import COMMANDS as OPERATOR_COMMANDS
from .operate import main as operate
from .profile import ProfileError, available_profiles, config_root, load_profile


def _parse_kv(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ProfileError(f"--arg expects KEY=VALUE, got '{item}'")
        out[key] = value
    return out


def _seconds(text: str) -> float:
    """A --duration: finite and > 0 (argparse turns the error into exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


def _names(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def cmd_launch(ns: argparse.Namespace) -> int:
    from .launcher import Launcher

    args = _parse_kv(ns.arg)
    if ns.engage:
        args["engage"] = "true"
    from .launch_set import apply_settings, describe

    profile = apply_settings(load_profile(ns.profile, args), ns.set).part(_names(ns.only), _names(ns.without))
    log_dir = Path(profile.variables["run_dir"]) / "logs" if "run_dir" in profile.variables else None
    print(f"[uwarm launch] profile '{profile.name}': {profile.description}", flush=True)
    if ns.set:
        print(f"[uwarm launch] set: {describe(ns.set)}", flush=True)
    return Launcher(profile, log_dir=log_dir).run(duration_s=ns.duration)


def cmd_run(ns: argparse.Namespace) -> int:
    exe = resolve_executable(ns.package, ns.executable)
    os.execv(str(exe), [str(exe), *ns.args])
    return 0  # not reached


def _demo_run(scenario: str, controller: str, bags: Path, stamp: str, timeout: float,
              model: Path | None = None) -> Path | None:
    """One lockstep run of ``scenario`` under ``controller`` (``model``: a params overlay for it, the run
    named ``commissioned``): its bag, or None if not recorded whole."""
    from .launcher import Launcher
    from .report import cut_short, write_report

    run = f"{scenario}-{controller}{'-commissioned' if model else ''}-{stamp}"
    run_dir = (bags / run).resolve()
    args = {"scenario": scenario, "clock": "lockstep", "run_dir": str(run_dir), "run": run,
            "controller": controller, "engage": "true", **({"model": str(model)} if model else {})}
    profile = load_profile("sim", args)
    print(f"[uwarm demo] {scenario} under {controller}{f' with {model.name}' if model else ''}, lockstep, "
          f"bag in {run_dir}", flush=True)
    code = Launcher(profile, log_dir=run_dir / "logs").run(duration_s=timeout)
    bag = run_dir / f"{run}.mcap"
    if code != 0 or not bag.is_file():
        print(f"[uwarm demo] run failed (launch exit code {code}); logs in {run_dir / 'logs'}", file=sys.stderr)
        return None
    report = write_report(bag, run_dir, quiet=True)  # each run keeps its own report.json (rmse_rad, ...)
    if not report["complete"]:
        print(f"[uwarm demo] {bag} is damaged: {report['warnings']}", file=sys.stderr)
        return None
    if not report["run_complete"]:  # the report's rule, the only one: recorded for the scenario's duration_s
        print(f"[uwarm demo] run incomplete: {cut_short(report)}", file=sys.stderr)
        return None
    return bag


def _commissioned_overlay(scenario: str) -> Path | None:
    """The default controller's overlay for the simulated arm's own delay, as commissioning gives it
    (``uwarm experiment tune --delay-known S --write``), if one is committed."""
    from uwarm_lab.tuned_files import simulated_arm_overlay

    from uwarm_control import registry

    path = simulated_arm_overlay(config_root() / "config", registry.DEFAULT, scenario)
    return path if path.is_file() else None


def cmd_demo(ns: argparse.Namespace) -> int:
    """The main job: a scenario in lockstep under each controller, one bag each, one comparison report."""
    from uwarm_sim.scenarios import scenario_path

    from .report import write_report

    scenario_path(config_root() / "config", ns.scenario)  # an unknown scenario fails before any run
    stamp = time.strftime("%Y%m%dT%H%M%S")
    bags: list[Path] = []
    from uwarm_control import registry

    names = registry.parse(ns.controllers) if ns.controllers is not None else list(registry.tuned())
    runs = [(c, None) for c in names]
    commissioned = _commissioned_overlay(ns.scenario)
    if commissioned is not None and registry.DEFAULT in names:  # beside the default: the arm commissioned
        runs.insert(names.index(registry.DEFAULT) + 1, (registry.DEFAULT, commissioned))
    for controller, model in runs:
        bag = _demo_run(ns.scenario, controller, Path(ns.bags), stamp, ns.timeout, model)
        if bag is None:
            return 1
        bags.append(bag)
    out = (Path(ns.bags) / f"{ns.scenario}-compare-{stamp}").resolve()
    write_report(bags, out)  # prints the Table 4-style RMSE table
    print(f"[uwarm demo] report: {out / 'report.md'}")
    return 0


def cmd_controllers(ns: argparse.Namespace) -> int:
    """Every registered controller: its name, params file, whether the tuning procedure searches it, what it is."""
    from uwarm_control import registry

    for d in registry.descriptors():
        print(f"{d.name:<12} {d.config_text:<22} {'tuned' if d.tuning else 'fixed':<6} {d.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="uwarm", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("launch", help="start a node graph from a profile")
    p.add_argument("profile", help="profile name (config/profiles/NAME.yaml)")
    p.add_argument("--duration", type=_seconds, default=None, help="stop after S seconds (wall clock)")
    p.add_argument("--arg", action="append", default=[], metavar="KEY=VALUE", help="profile argument")
    p.add_argument("--set", action="append", default=[], metavar="NODE.KEY=VALUE",
                   help="any declared parameter of a node of the graph (driver_node.limits.torque=[8,3]), checked "
                        "against its declaration before anything starts; wins over the params files")
    p.add_argument("--engage", action="store_true",
                   help="once the graph is ready, arm the plant and start the reference (demos, tests); "
                        "the same as --arg engage=true")
    p.add_argument("--only", default="", metavar="NODE,...",
                   help="run only these nodes of the profile (a graph split over hosts: this host's part)")
    p.add_argument("--without", default="", metavar="NODE,...",
                   help="run the profile without these nodes (they run on another host)")
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("run", help="run a package's executable, as `ros2 run` does")
    p.add_argument("package")
    p.add_argument("executable")
    p.add_argument("args", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_run)


    p = sub.add_parser("demo", help="lockstep simulation of a scenario under ADRC, recorded and reported")
    p.add_argument("--scenario", default="paper_disturbance")
    p.add_argument("--bags", default=str(config_root() / "bags"), help="where runs are written")
    p.add_argument("--controllers", default=None,
                   help="comma-separated controllers, one run each (default: every tuned one, ADRC against the "
                        "baselines tuned by the same procedure: the paper's PD-FL and CSMC, and PID-FL and PID)")
    p.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit for the run, s")
    p.set_defaults(func=cmd_demo)

    # Listed for --help only: main() hands these to their modules before parsing.
    sub.add_parser("experiment", help="offline scenario runs and sweeps, no ROS (uwarm experiment --help)")
    sub.add_parser("replay", help="republish a bag with its recorded timing (uwarm replay --help)")
    sub.add_parser("report", help="tables, figures and report.md from one or more bags (uwarm report --help)")
    sub.add_parser("bag", help="bag info, and recovery of a crashed bag (uwarm bag --help)")
    sub.add_parser("identify", help="the arm's base parameters from excitation runs, as a params overlay "
                   "(uwarm identify --help)")
    sub.add_parser("margins", help="each controller's delay, gain and phase margins and rho interval, from its "
                   "sampled loop (uwarm margins --help)")
    sub.add_parser("status", help="health of a running graph, from /diagnostics (uwarm status --help)")
    sub.add_parser("param", help="list, get, set or describe a running node's parameters, through its own "
                   "parameter services (uwarm param --help)")
    sub.add_parser("params", help="write docs/parameters.md from the nodes' declarations (uwarm params --help)")
    sub.add_parser("live-token", help="print or rotate the live bridge's operator token on this host "
                   "(uwarm live-token --help)")
    for name, text in (("arm", "arm the plant (/plant/arm)"),
                       ("disarm", "stop: the drives hold, then torque off (--off: now)"),
                       ("hold", "bring the reference to rest where it is"),
                       ("start", "start the reference from where the arm is (--source S)"),
                       ("reset-faults", "clear the plant's faults (stays disarmed)"),
                       ("engage", "wait for the graph, then arm and start (what launch --engage runs)")):
        sub.add_parser(name, help=f"{text} (uwarm {name} --help)")

    sub.add_parser("controllers", help="list the registered controllers (uwarm's and other packages')").set_defaults(
        func=cmd_controllers)
    sub.add_parser("profiles", help="list launch profiles").set_defaults(
        func=lambda ns: print("\n".join(available_profiles())) or 0)
    return parser


DELEGATED = {"experiment": "uwarm_lab.experiment", "replay": "uwarm_tools.replay", "report": "uwarm_tools.report",
             "bag": "uwarm_tools.bag.cli", "identify": "uwarm_tools.identify",
             "status": "uwarm_tools.status", "params": "uwarm_tools.paramdocs", "param": "uwarm_tools.param_cli",
             "margins": "uwarm_control.margins", "live-token": "uwarm_tools.live_token"}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in OPERATOR_COMMANDS:
        return operate(argv[0], argv[1:])
    if argv and argv[0] in DELEGATED:
        # Their options are their modules' own: hand over before argparse sees `--scenario`.
        import importlib

        return int(importlib.import_module(DELEGATED[argv[0]]).main(argv[1:]) or 0)
    try:
        ns = build_parser().parse_args(argv)  # inside: the demo's default --bags needs the config root
        return int(ns.func(ns) or 0)
    except (ProfileError, ResolveError, ConfigError, ResourceBusyError) as exc:
        print(f"uwarm: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
