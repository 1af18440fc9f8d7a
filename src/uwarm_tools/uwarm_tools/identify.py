"""``uwarm identify BAG [BAG ...] [--out FILE]``: the arm's base parameters from recorded runs.

Reads each bag's ``/joint_states`` (stamp, position, effort) through uwarm_tools.bag and hands
them to uwarm_control.identification (the maths). The torque: ``JointState.effort``, the plant's
own report of the torque in effect (sim_node: the drive torque after the command delay, saturated,
speed-derated; driver_node: the drives' actual-torque readings), where it is there; otherwise the
command on ``/joint_command`` (stamped with the state it answers, so held over the next period).
Samples while the plant reports zero torque on every joint (disarmed) split a run into segments.

Writes ``--out`` (a params file, ``/**`` section: load it after config/arm.yaml and every
model-based controller takes the identified model as its nominal one), a PNG beside it (measured
vs predicted torque per joint) and prints the parameters with their standard deviations.
The arm's geometry (the drag strips) and the friction's w_s come from the bag's run configuration
(the sim's or a controller's), else from config/arm.yaml. The command delay is estimated
(uwarm_control.identification, step 5: whole periods from the commands against the torque in
effect, the rest by profile least squares) and written as ``loop.command_delay_s``, the
controllers' model of it; ``--delay S`` holds it instead.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from uwarm_core.config import ConfigError, load_params
from uwarm_core.identified import BASE, DRAG, NAMES
from uwarm_core.model import ArmParams
from uwarm_core.names import JOINT_COMMAND, JOINT_STATES, RUN_CONFIG

from .bag import BagError, read_messages
from .profile import config_root

_MIN_SEGMENT_S = 5.0  # a shorter armed stretch carries too little to fit after the filters' ends are cut


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


def read_bag(path: Path, joints: Sequence[str]) -> tuple[list[Any], dict[str, dict[str, Any]], str]:
    """The bag's segments (uwarm_control.identification.Segment), its nodes' parameters, the torque's source."""
    from uwarm_control.identification import Segment

    states: dict[float, tuple[np.ndarray, np.ndarray | None]] = {}
    commands: dict[float, np.ndarray] = {}
    configs: dict[str, dict[str, Any]] = {}
    for m in read_messages(path, [JOINT_STATES, JOINT_COMMAND, RUN_CONFIG], recover=True):
        msg = m.message
        if m.topic == RUN_CONFIG:
            doc = yaml.safe_load(msg.data)
            if isinstance(doc, dict):
                configs[str(doc.get("node", "")).lstrip("/")] = doc.get("parameters") or {}
            continue
        names = list(msg.name)
        if not all(j in names for j in joints):
            continue
        order = [names.index(j) for j in joints]
        if m.topic == JOINT_STATES:
            effort = np.array([msg.effort[i] for i in order]) if len(msg.effort) == len(names) else None
            states.setdefault(_stamp(msg), (np.array([msg.position[i] for i in order]), effort))
        else:
            commands[_stamp(msg)] = np.array([msg.effort[i] for i in order])
    if not states:
        raise ConfigError(f"{path}: no joint states ({JOINT_STATES}) with joints {list(joints)}")
    t = np.array(sorted(states))
    q = np.array([states[s][0] for s in t])
    if all(states[s][1] is not None for s in t):
        tau, source = np.array([states[s][1] for s in t]), "JointState.effort (the plant's applied torque)"
    elif commands:
        # A command stamped t_k is held over (t_k, t_k+1]: the torque in effect at t_k+1.
        tau = np.array([commands.get(p, np.full(2, np.nan)) for p in np.concatenate(([np.nan], t[:-1]))])
        source = f"{JOINT_COMMAND} (the command; no effort in the joint states)"
    else:
        raise ConfigError(f"{path}: no torque: neither JointState.effort nor {JOINT_COMMAND}")
    cmd = np.array([commands.get(s, np.full(2, np.nan)) for s in t])  # the command answering each state
    live = np.all(np.isfinite(tau), axis=1) & np.any(tau != 0.0, axis=1)
    segments = []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], live.astype(int), [0]))))
    for k, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        if t[b - 1] - t[a] >= _MIN_SEGMENT_S:
            segments.append(Segment(t[a:b] - t[a], q[a:b], tau[a:b], f"{path.stem}#{k}", cmd[a:b]))
    if not segments:
        raise ConfigError(f"{path}: no stretch of at least {_MIN_SEGMENT_S:g} s with torque applied")
    return segments, configs, source


def _pick(configs: dict[str, dict[str, Any]], key: str, fallback: dict[str, Any]) -> Any:
    for node in ("sim_node", "adrc_node", "driver_node", "reference_node"):
        if key in configs.get(node, {}):
            return configs[node][key]
    return fallback.get(key)


def plot(result: Any, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    offset = 0.0
    for seg in result.segments:
        pred = result.predict(seg)
        first = offset == 0.0
        for j in range(2):
            axes[j].plot(seg.t + offset, seg.tau[:, j], color="k", lw=1.0, label="measured" if first else None)
            axes[j].plot(seg.t + offset, pred[:, j], color="tab:red", lw=0.8, ls="--",
                         label="identified model" if first else None)
            axes[2].plot(seg.t + offset, seg.tau[:, j] - pred[:, j], lw=0.8, color=("tab:blue", "tab:orange")[j],
                         label=f"joint {j + 1}" if first else None)
        offset += float(seg.t[-1]) + 1.0
    for j in range(2):
        axes[j].set_ylabel(f"joint {j + 1} torque [N m]")
        axes[j].set_title(f"joint {j + 1}: RMS residual {result.rms[j]:.4f} N m", fontsize=9)
    axes[2].set_ylabel("measured - model [N m]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s] (runs one after another, low-pass filtered)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def table(result: Any, true: dict[str, float] | None = None) -> str:
    head = "| parameter | unit | identified | std |" + (" true | error |" if true else "")
    rows = [head, "|" + "---|" * (6 if true else 4)]
    for n in NAMES:
        unit = BASE[n][0]
        std = "held" if n in result.held else f"{result.std[n]:.4f}"
        row = f"| {n} | {unit} | {result.theta[n]:.4f} | {std} |"
        if true:
            row += f" {true[n]:.4f} | {result.theta[n] - true[n]:+.4f} |"
        rows.append(row)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    from uwarm_control.identification import Filtering, estimate_delay, identify, whole_periods, write_overlay

    ap = argparse.ArgumentParser(prog="uwarm identify", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bags", nargs="+", help="bags (.mcap files or rosbag2 directories) of excitation runs")
    ap.add_argument("--out", default="identified.yaml", help="the overlay to write (a PNG goes beside it)")
    ap.add_argument("--hold-drag", action="store_true",
                    help="hold the drag coefficients at water.drag_coefficient instead of estimating them "
                         "(for runs too slow to see drag; docs/commissioning.md)")
    ap.add_argument("--delay", type=float, default=None,
                    help="hold the command delay at this [s] (default: estimated from the runs, and written into "
                         "the overlay as loop.command_delay_s)")
    ap.add_argument("--cutoff", type=float, default=Filtering.cutoff_hz, help="low-pass cutoff [Hz]")
    ns = ap.parse_args(argv)
    try:
        arm_file = config_root() / "config" / "arm.yaml"
        fallback = {**load_params(arm_file, "sim_node")}
        segments: list[Any] = []
        configs: dict[str, dict[str, Any]] = {}
        sources = set()
        for bag in ns.bags:
            joints = fallback.get("arm.joint_names", ["joint1", "joint2"])
            segs, cfg, source = read_bag(Path(bag), joints)
            segments += segs
            configs = configs or cfg
            sources.add(source)
        arm_keys = {k: v for node in ("adrc_node", "sim_node") for k, v in configs.get(node, {}).items()
                    if k.startswith(("arm.", "water."))} or {k: v for k, v in fallback.items()
                                                              if k.startswith(("arm.", "water."))}
        arm = ArmParams.from_params(arm_keys)
        ws = _pick(configs, "actuators.friction_velocity_scale", fallback) or (0.02, 0.02)
        hold = {} if not ns.hold_drag else {n: float(arm.drag_coefficient[i]) for i, n in enumerate(DRAG)}
        filtering = Filtering(cutoff_hz=ns.cutoff)
        if ns.delay is not None:
            if not 0.0 <= ns.delay <= 0.5:
                raise ConfigError(f"--delay {ns.delay!r}: allowed range [0, 0.5] s")
            result, delay_text = identify(segments, arm, ws, ns.delay, hold, filtering), f"{ns.delay:g} s (given)"
        else:
            lags = [m for m in (whole_periods(s.tau, s.commanded) for s in segments if s.commanded is not None)
                    if m is not None]
            periods = max(set(lags), key=lags.count) if lags else 0
            result = estimate_delay(segments, arm, ws, hold, filtering, periods)
            e = result.delay
            delay_text = (f"{1e3 * e.delay_s:.0f} ms (estimated; 1-sigma profile interval [{1e3 * e.low_s:.0f}, "
                          f"{1e3 * e.high_s:.0f}] ms, {periods} whole period(s) "
                          f"{'from the commands' if lags else 'assumed: no commands recorded'}; "
                          "the closed loop biases it: bench/results/identification.md)")
    except (ConfigError, BagError) as exc:
        print(f"uwarm identify: {exc}", file=sys.stderr)
        return 2
    out = write_overlay(result, ns.out, ", ".join(Path(b).name for b in ns.bags))
    png = plot(result, out.with_suffix(".png"))
    print(f"torque: {'; '.join(sorted(sources))}; command delay {delay_text}; {len(segments)} segment(s), "
          f"{result.samples} samples; regressor condition {result.condition:.1f}")
    print(table(result))
    print(f"RMS residual: joint 1 {result.rms[0]:.4f} N m, joint 2 {result.rms[1]:.4f} N m")
    print(f"overlay: {out}\nfigure: {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
