"""The pool layout for Foxglove or Lichtblick (config/foxglove/pool_layout.json), generated here.

    python -m uwarm_tools.live_layout [--check]      # write the file (--check: exit 1 if it differs)

One place builds it from the graph's own names (uwarm_core.names, the engagement's topic, live_node's
services), the report's settling band (``SETTLE_BAND_RAD``) and the arm's torque limits
(config/arm.yaml ``torque_limit``), so a renamed topic or a new limit is a regenerated file, checked by
tests/test_live.py against the topic names and the .msg fields. Panels:

- joint angle vs reference, per joint (Plot: /joint_states position, /reference position);
- tracking error (/adrc/state error) with the +-0.02 rad band;
- commanded vs applied torque per joint against its limits: /joint_command effort (the controller's),
  /joint_states effort (the plant's report), /adrc/state tau_applied (what the observer took);
- the ESO's z3 beside the simulator's true total disturbance (/sim/ground_truth, a sim graph only);
- the engagement and the driver's state (Raw Messages), the diagnostics (Diagnostics summary);
- the loop's parameters; buttons for arm, hold, start and disarm (Call Service, live_node's services: the
  operator commands' requests open, with an empty ``token`` to paste the host's token into);
- the arm in 3D: two URDF layers of the plant's /robot_description, the measured tree (solid) and the
  reference's ghost (translucent, the frame prefix of uwarm_tools.live_frames.GHOST), moved by live_node's
  FrameTransforms channels.

The band and the limits are reference lines: a Plot series whose path is a number is drawn as a
horizontal line at that value (Foxglove's and Lichtblick's Plot). Joints are indexed as the plant
publishes them (joint1, joint2: sim_node and driver_node order them so; a message path cannot select a
parallel array by name).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from uwarm_core.engagement import ARM_SERVICE, DISARM_SERVICE, ENGAGEMENT_TOPIC, HOLD_SERVICE, START_SERVICE
from uwarm_core.model import ArmParams
from uwarm_core.names import (
    ADRC_STATE,
    DIAGNOSTICS,
    DRIVER_STATUS,
    GROUND_TRUTH,
    JOINT_COMMAND,
    JOINT_STATES,
    REFERENCE,
    ROBOT_DESCRIPTION,
)
from uwarm_core.paths import config_dir
from uwarm_core.urdf import WORLD

from .generated import write_or_check
from .live import SERVICES, TOKEN_FIELD
from .live_frames import GHOST, MEASURED
from .report.metrics import SETTLE_BAND_RAD

LAYOUT = Path("foxglove") / "pool_layout.json"  # under config/
JOINTS = ("joint1", "joint2")
COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#7f7f7f")


def _series(path: str, label: str, color: str, dashed: bool = False) -> dict[str, Any]:
    s = {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label, "color": color}
    return {**s, "lineSize": 1} if dashed else s


def _line(value: float, label: str) -> dict[str, Any]:
    """A reference line: a series whose path is a number."""
    return _series(f"{value:g}", label, COLORS[4], dashed=True)


def _plot(title: str, series: list[dict[str, Any]]) -> dict[str, Any]:
    return {"foxglovePanelTitle": title, "paths": series, "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": True, "isSynced": True,
            "xAxisVal": "timestamp", "followingViewWidth": 30, "sidebarDimension": 240}


def _urdf_layer(label: str, prefix: str, color: str, opacity: float, order: int) -> dict[str, Any]:
    """The plant's /robot_description drawn at the frames ``prefix + link`` (Foxglove's URDF layer)."""
    return {"layerId": "foxglove.Urdf", "instanceId": f"urdf-{prefix or 'measured'}", "label": label, "visible": True,
            "order": order, "sourceType": "topic", "topic": ROBOT_DESCRIPTION, "framePrefix": prefix,
            "controlMode": "transforms", "displayMode": "visual", "fallbackColor": color, "opacity": opacity,
            "showAxis": False, "showOutlines": True}


def _arm_3d() -> dict[str, Any]:
    """The arm seen across its plane (world's x-z, z up): measured solid, the reference's ghost translucent."""
    return {"foxglovePanelTitle": "the arm: measured, and the reference's ghost",
            "followTf": WORLD, "followMode": "follow-none",
            "cameraState": {"perspective": True, "distance": 1.5, "phi": 80.0, "thetaOffset": 0.0,
                            "targetOffset": [0.25, 0.0, 0.0], "fovy": 45.0, "near": 0.01, "far": 100.0},
            "scene": {"transforms": {"showLabel": False, "axisSize": 0.05}},
            "transforms": {}, "topics": {},
            "layers": {
                "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "visible": True, "order": 1,
                         "frameId": WORLD, "size": 2.0, "divisions": 20, "lineWidth": 1.0, "color": "#248eff66"},
                "urdf-measured": _urdf_layer(f"measured ({JOINT_STATES})", MEASURED.prefix, "#e69a28", 1.0, 2),
                "urdf-ghost": _urdf_layer(f"reference ({REFERENCE})", GHOST.prefix, "#1565c0", 0.35, 3),
            }}


def build(torque_limit: list[float]) -> dict[str, Any]:
    panels: dict[str, dict[str, Any]] = {}
    for i, joint in enumerate(JOINTS):
        panels[f"Plot!angle{i + 1}"] = _plot(f"{joint}: angle vs reference [rad]", [
            _series(f"{JOINT_STATES}.position[{i}]", "measured", COLORS[0]),
            _series(f"{REFERENCE}.position[{i}]", "reference", COLORS[1], dashed=True)])
    panels["Plot!error"] = _plot(f"tracking error, band +-{SETTLE_BAND_RAD:g} rad", [
        *(_series(f"{ADRC_STATE}.error[{i}]", j, COLORS[i]) for i, j in enumerate(JOINTS)),
        _line(SETTLE_BAND_RAD, "band"), _line(-SETTLE_BAND_RAD, "band")])
    for i, joint in enumerate(JOINTS):
        title = f"{joint}: commanded vs applied torque, limit +-{torque_limit[i]:g} [N m]"
        panels[f"Plot!torque{i + 1}"] = _plot(title, [
            _series(f"{JOINT_COMMAND}.effort[{i}]", "commanded", COLORS[0]),
            _series(f"{JOINT_STATES}.effort[{i}]", "applied (plant)", COLORS[1]),
            _series(f"{ADRC_STATE}.tau_applied[{i}]", "observer's", COLORS[2], dashed=True),
            _line(torque_limit[i], "limit"), _line(-torque_limit[i], "limit")])
    panels["Plot!z3"] = _plot("ESO z3 vs the sim's true total disturbance [rad/s^2]", [
        *(_series(f"{ADRC_STATE}.eso_z3[{i}]", f"z3 {j}", COLORS[i]) for i, j in enumerate(JOINTS)),
        *(_series(f"{GROUND_TRUTH}.total_disturbance[{i}]", f"true {j}", COLORS[i], dashed=True)
          for i, j in enumerate(JOINTS))])
    panels["RawMessages!engagement"] = {"foxglovePanelTitle": "engagement", "topicPath": ENGAGEMENT_TOPIC,
                                        "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "",
                                        "showFullMessageForDiff": False, "expansion": "all"}
    panels["RawMessages!driver"] = {"foxglovePanelTitle": "driver", "topicPath": DRIVER_STATUS,
                                    "diffEnabled": False, "diffMethod": "custom", "diffTopicPath": "",
                                    "showFullMessageForDiff": False, "expansion": "all"}
    panels["DiagnosticSummary!diag"] = {"foxglovePanelTitle": "diagnostics", "topicToRender": DIAGNOSTICS,
                                        "minLevel": 0, "pinnedIds": [], "hardwareIdFilter": "", "sortByLevel": True}
    panels["Parameters!loop"] = {"foxglovePanelTitle": "loop parameters (adrc_node)"}
    panels["3D!arm"] = _arm_3d()
    buttons = (("arm", ARM_SERVICE, "#2e7d32"), ("hold", HOLD_SERVICE, "#f9a825"),
               ("start", START_SERVICE, "#1565c0"), ("disarm", DISARM_SERVICE, "#c62828"))
    needs_token = {s.name: s.needs_token for s in SERVICES}
    for label, service, color in buttons:
        # An operator command carries the host's token (docs/live.md): its request opens for the paste.
        token = needs_token[service]
        panels[f"CallService!{label}"] = {"foxglovePanelTitle": label, "serviceName": service,
                                          "requestPayload": json.dumps({TOKEN_FIELD: ""}) if token else "{}",
                                          "layout": "vertical", "editingMode": token, "buttonText": label,
                                          "buttonTooltip": f"{service} (uwarm {label})", "buttonColor": color,
                                          "timeoutSeconds": 15}

    def split(first: Any, second: Any, direction: str, pct: float = 50) -> dict[str, Any]:
        return {"first": first, "second": second, "direction": direction, "splitPercentage": pct}

    plots = split(split(split("Plot!angle1", "Plot!angle2", "column"), "Plot!error", "column", 66),
                  split(split("Plot!torque1", "Plot!torque2", "column"), "Plot!z3", "column", 66), "row")
    side = split(split(split("CallService!arm", "CallService!hold", "row"),
                       split("CallService!start", "CallService!disarm", "row"), "row"),
                 split("3D!arm", split(split("RawMessages!engagement", "RawMessages!driver", "column"),
                                       split("DiagnosticSummary!diag", "Parameters!loop", "column"), "column", 60),
                       "column", 45), "column", 12)
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": split(plots, side, "row", 68)}


def render(root: Path | None = None) -> str:
    cfg = root or config_dir()
    limit = [float(v) for v in ArmParams.from_file(cfg / "arm.yaml").torque_limit]
    return json.dumps(build(limit), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m uwarm_tools.live_layout", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="exit 1 if the file differs from what is generated")
    ns = parser.parse_args(argv)
    return write_or_check(config_dir() / LAYOUT, render(), ns.check, "python -m uwarm_tools.live_layout")


if __name__ == "__main__":
    sys.exit(main())
