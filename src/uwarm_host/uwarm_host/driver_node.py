"""driver_node composed: uwarm_driver's driver_node with the control loop in its cycle (uwarm_host.composed).

    uwarm run uwarm_host driver_node --ros-args -p composed:=true ...   (what hil_composed and rig_composed start)

The node is the driver's own (its name, topics, services and parameters); this executable hands it
the loop through its injection point (uwarm_driver.hosted). With ``composed: false`` it is the plain
driver.
"""

from __future__ import annotations

from uwarm_driver import driver_node

from .composed import ComposedLoop


def main(args: list[str] | None = None) -> int:
    return driver_node.main(args, hosted=ComposedLoop)


if __name__ == "__main__":
    raise SystemExit(main())
