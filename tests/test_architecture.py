"""Where imports may go.

- The written rules (.importlinter, drawn in docs/architecture.md), checked statically by
  import-linter: packages import downwards only (control and the simulator side by side under the
  lab, driver and control side by side under the host), the core and the control laws import no
  ROS, the rig's nodes never reach the simulator, and no package has an import cycle.
- What a process really loads: the pure core loads no ROS and nothing of ours; the rig's nodes
  (controller, reference, driver, the composed driver) load nothing of the simulator, nor canopen;
  uwarm_control loads neither the simulator nor dask; uwarm_driver loads no controller. Each check imports
  in a fresh interpreter and looks at sys.modules, so a lazy import inside a function (the
  virtual hardware, canopen for a CAN rig) does not count, and a top-level one anywhere does."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from support import PYTHON_PACKAGES

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.untimed  # imports in fresh processes from the install: no graph, no timing

CORE = ("uwarm_core.config", "uwarm_core.params", "uwarm_core.kernel", "uwarm_core.model", "uwarm_core.engagement",
        "uwarm_core.loop_stats", "uwarm_core.catalog", "uwarm_core.paths", "uwarm_core.names",
        "uwarm_core.urdf")
RIG = ("uwarm_control.adrc_node", "uwarm_control.reference_node", "uwarm_driver.driver_node",
       "uwarm_host.driver_node")


def _loaded(modules: tuple[str, ...], then: str = "") -> list[str]:
    code = (f"import sys\nfor m in {list(modules)!r}:\n    __import__(m)\n{then}\n"
            "import json\nprint(json.dumps(sorted(sys.modules)))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p), "UWARM_SIM_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def _package_modules(package: str) -> tuple[str, ...]:
    """Every module of one of our packages, by its source files."""
    top = ROOT / "src" / package
    names = []
    for path in sorted((top / package).rglob("*.py")):
        parts = path.relative_to(top).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return tuple(names)


def test_the_core_imports_no_ros_and_nothing_of_ours():
    loaded = _loaded(CORE)
    ours = sorted({m.split(".")[0] for m in loaded if m.startswith("uwarm_")} - {"uwarm_core"})
    assert ours == [], f"uwarm_core imports {ours}"
    ros = [m for m in loaded if m.split(".")[0] in ("rclpy", "rcl_interfaces", "builtin_interfaces", "uwarm_msgs")]
    assert ros == [], f"uwarm_core imports ROS: {ros[:5]}"


@pytest.mark.parametrize("module", RIG)
def test_the_rigs_nodes_import_nothing_of_the_simulator(ros_workspace, module):
    loaded = _loaded((module,))
    assert module in loaded
    assert [m for m in loaded if m.split(".")[0] in ("uwarm_sim", "uwarm_virtual")] == [], \
        f"{module} loads the simulator or the virtual hardware"
    assert "canopen" not in loaded, f"{module} loads python-canopen at import (an RS232 rig needs none)"


def test_control_loads_neither_the_simulator_nor_dask(ros_workspace):
    """Control and the simulator side by side, the lab above both: a fresh interpreter that imports
    uwarm_control and every module of it (the nodes, the loop, the laws, margins, identification)
    has nothing of uwarm_sim, uwarm_lab or dask in sys.modules."""
    modules = _package_modules("uwarm_control")
    assert {"uwarm_control", "uwarm_control.adrc_node", "uwarm_control.loop_runner",
            "uwarm_control.margins"} <= set(modules)
    loaded = _loaded(modules)
    assert set(modules) <= set(loaded)
    found = [m for m in loaded if m.split(".")[0] in ("uwarm_sim", "uwarm_lab", "dask", "distributed")]
    assert found == [], f"uwarm_control loads the simulator, the lab or dask: {found[:5]}"


def test_the_driver_loads_no_controller(ros_workspace):
    """Driver and control side by side under the host: a fresh interpreter that imports uwarm_driver and
    every module of it (driver_node, the transports, the hosted loop's interface) has nothing of
    uwarm_control (nor of the host or the lab) in sys.modules; the host's driver_node does load the loop."""
    modules = _package_modules("uwarm_driver")
    assert {"uwarm_driver", "uwarm_driver.driver_node", "uwarm_driver.hosted"} <= set(modules)
    loaded = _loaded(modules)
    assert set(modules) <= set(loaded)
    found = [m for m in loaded if m.split(".")[0] in ("uwarm_control", "uwarm_host", "uwarm_lab")]
    assert found == [], f"uwarm_driver loads controller code: {found[:5]}"
    assert "uwarm_control.loop_runner" in _loaded(("uwarm_host.driver_node",))


def test_the_import_rules_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    assert lint.is_file(), f"{lint}: import-linter is missing (requirements/python.txt; make setup installs it)"
    src = [str(ROOT / "src" / p) for p in PYTHON_PACKAGES]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([*src, os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "0 broken" in out.stdout, out.stdout[-2000:]


def test_an_rs232_rig_loads_no_canopen(ros_workspace, tmp_path):
    """The driver's RS232 transport, built as driver_node builds it, without python-canopen."""
    then = ("from uwarm_driver.transport import DriveLimits, make_transport\n"
            f"link = make_transport({{'transport': 'rs232', 'rs232.port': {str(tmp_path / 'tty')!r}}}, "
            "DriveLimits(0.05, (6.8, 4.2), (28.0, 11.0)))\n"
            "assert link.name == 'rs232', link.name\n")
    loaded = _loaded(("uwarm_driver.driver_node",), then)
    assert "uwarm_driver.serial_link" in loaded
    assert not [m for m in loaded if m.split(".")[0] in ("canopen", "can")], "an RS232 rig loads python-can/canopen"


def test_the_controller_and_the_reference_start_without_numba_or_scipy(ros_workspace):
    """Start-up (issue 12 item 7): the processes that evaluate the model a few times per period run
    its kernels as Python (kernel.interpret(), first thing in their main) and so load neither numba
    (~0.7 s of CPU) nor scipy (~0.4 s): adrc_node's loop is built with every hosted law warmed up,
    as the node builds it, and its laws give the compiled kernels' torques."""
    cfg = ROOT / "config"
    files = [str(cfg / f"{f}.yaml") for f in ("arm", "adrc", "pd_fl", "csmc", "pid_fl", "pid")]
    then = ("import numpy as np\n"
            "from uwarm_core import kernel\n"
            "from uwarm_core.config import load_params\n"
            "from uwarm_control.loop_runner import ControlLoop\n"
            "kernel.interpret()\n"
            f"loop = ControlLoop(load_params({files!r}, 'adrc_node'))\n"
            "q, z = np.array([1.0, 0.3]), np.zeros(2)\n"
            "out = {}\n"
            "for name in ('adrc', 'pd_fl', 'csmc'):\n"
            "    law = loop.laws.build(name, loop.params)\n"
            "    law.reset(q)\n"
            "    out[name] = law.update(q, z + 0.1, q + 0.01, z, z, applied=z).tolist()\n"
            "print(json.dumps(out))\n")
    code = (f"import json, sys\nfor m in {list(RIG[:2])!r}:\n    __import__(m)\n{then}"
            "print(json.dumps(sorted(sys.modules)))\n")
    env = {k: v for k, v in os.environ.items() if k != "UWARM_SIM_JIT"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()
    torques, loaded = json.loads(lines[-2]), json.loads(lines[-1])
    heavy = [m for m in loaded if m.split(".")[0] in ("numba", "scipy")]
    assert heavy == [], f"a controller process loads numba or scipy: {heavy[:5]}"
    # The same laws in this (compiled) process: the Python kernels are the same equations.
    import numpy as np
    from uwarm_control.loop_runner import ControlLoop
    from uwarm_core.config import load_params

    from uwarm_core import kernel

    assert kernel.JIT
    loop = ControlLoop(load_params(files, "adrc_node"))
    q, z = np.array([1.0, 0.3]), np.zeros(2)
    for name, tau in torques.items():
        law = loop.laws.build(name, loop.params)
        law.reset(q)
        np.testing.assert_allclose(law.update(q, z + 0.1, q + 0.01, z, z, applied=z), tau, rtol=1e-12, atol=1e-12)
