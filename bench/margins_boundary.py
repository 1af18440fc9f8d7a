"""The margins' prediction against simulation: the (delay, rho) plane of every controller, the
linearized loop's stability boundary (uwarm_control.margins) and the robustness study's runs over it.

    bash -c 'source scripts/env.sh && python bench/margins_boundary.py [STUDY.jsonl]'
    (make bench BENCH=margins_boundary)

STUDY.jsonl: every run of `uwarm experiment robustness` (default bench/results/robustness.jsonl). A run
is predicted to hold when the controller, built with the run's rho, has a stable sampled loop on
every joint at the run's command delay (``Controller.linear_joints``, ``sampled.radius``); the
payload, friction, current and noise of the run are not in the prediction (a payload lowers the
loop gain below rho: the boundary is drawn at the nominal inertia). Writes
bench/results/margins_boundary.png; prints the misclassified runs per controller.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("uwarm_core", "uwarm_sim", "uwarm_control"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

import numpy as np  # noqa: E402
from uwarm_control.controllers import controller_params, make_controller  # noqa: E402
from uwarm_control.margins import holds  # noqa: E402
from uwarm_core.config import ConfigError  # noqa: E402

CFG = ROOT / "config"
OUT = ROOT / "bench" / "results" / "margins_boundary.png"
DELAYS = np.linspace(0.0, 0.04, 41)
RHOS = np.linspace(0.5, 1.5, 41)


def predicted(name: str, params: dict, rho: float, delay: float) -> bool:
    """The linearized loop holds ``delay`` at ``rho``; a law that refuses this rho (its own check: the
    loop unstable even without added delay) is predicted to fail."""
    try:
        return holds(make_controller(name, {**params, "rho": rho}), (delay,))
    except ConfigError:
        return False


def main(argv: list[str]) -> int:
    study = Path(argv[0]) if argv else ROOT / "bench" / "results" / "robustness.jsonl"
    # the study's journal: one {"key", "record"} line per finished run (uwarm_lab.distributed)
    runs = [json.loads(line)["record"] for line in study.read_text().splitlines() if line.strip()]
    names = list(dict.fromkeys(r["controller"] for r in runs))
    params = controller_params(CFG)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 4.0 * rows), squeeze=False)
    print(f"Study: `{study.relative_to(ROOT) if study.is_relative_to(ROOT) else study}`, {len(runs)} runs.\n")
    print("| controller | runs | predicted to hold, failed | predicted to fail, held | misclassified |")
    print("|---|---:|---:|---:|---:|")
    for ax, name in zip(axes.ravel(), names, strict=False):
        grid = np.array([[predicted(name, params, float(r), float(d)) for d in DELAYS] for r in RHOS])
        ax.contourf(1e3 * DELAYS, RHOS, grid.astype(float), levels=[-0.5, 0.5, 1.5],
                    colors=["#f4cccc", "#d9ead3"])
        ax.contour(1e3 * DELAYS, RHOS, grid.astype(float), levels=[0.5], colors="k", linewidths=1.0)
        mine = [r for r in runs if r["controller"] == name]
        miss_fail = miss_hold = 0
        for r in mine:
            v = r["variation"]
            failed = r.get("failure") is not None or r.get("status") != "ok"
            stable = predicted(name, params, v["rho"], v["command_delay_s"])
            miss_fail += stable and failed
            miss_hold += (not stable) and (not failed)
            ax.plot(1e3 * v["command_delay_s"], v["rho"], "x" if failed else ".", ms=5 if failed else 3,
                    color="tab:red" if failed else "tab:blue")
        ax.set_title(f"{name}: {miss_fail + miss_hold} of {len(mine)} misclassified", fontsize=9)
        ax.set_xlabel("command delay [ms]")
        ax.set_ylabel("rho (loop gain over the model's)")
        print(f"| {name} | {len(mine)} | {miss_fail} | {miss_hold} | {miss_fail + miss_hold} "
              f"({100 * (miss_fail + miss_hold) / max(1, len(mine)):.1f} %) |")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle("linearized loop: stable (green) / unstable (red); runs: held (dot) / failed (x)", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT, dpi=100)
    plt.close(fig)
    print(f"\n![the (delay, rho) plane]({OUT.name})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
