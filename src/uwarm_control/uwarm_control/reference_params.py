"""reference_node's parameters, declared once (uwarm_core.params), without ROS: its own keys and
those of the cores it runs (the analytic reference, the approach, the planner and the arm it plans for).
"""

from __future__ import annotations

from uwarm_core.model import ARM
from uwarm_core.params import LOOP, NodeParams, Param, ParamGroup
from uwarm_ros.diagnostics import HEALTH

from .engaged_reference import APPROACH
from .excitation import FOURIER
from .planning import PLANNER
from .reference_sources import ANALYTIC, SOURCES

REFERENCE_OWN = ParamGroup("the reference node (uwarm_control.reference_node)", (
    Param("clock_mode", "str", "wall", "lockstep: the source runs from sim time 0 (the lockstep sim holds time "
          "until armed); otherwise it waits for the arming and /reference/start",
          choices=("lockstep", "realtime", "wall")),
    Param("source", "str", "analytic", "the source /reference/start runs; settable while running",
          choices=SOURCES, read_only=False),
    Param("joints", "strs", ("joint1", "joint2"), "the joints' names, in the reference's order"),
    Param("end_after_s", "float", 0.0, "wall clock: once the started analytic reference has run this long "
          "from its t = 0, the run is over and the node exits 0 (a profile's exit_ends_graph then stops the "
          "graph; scenario profiles give the scenario's duration_s); 0: run until stopped [s]", lo=0.0, hi=1e6),
))

REFERENCE_NODE = NodeParams("reference_node", "the joint reference on /reference at the control rate "
                            "(config/arm.yaml, config/reference.yaml, a scenario)",
                            (LOOP, REFERENCE_OWN, ANALYTIC, FOURIER, APPROACH, PLANNER, ARM, HEALTH))
