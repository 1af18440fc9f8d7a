"""recorder_node's parameters, declared once (uwarm_core.params), without ROS (config/recorder.yaml).

Numbers may come as either type (``--arg split_s=900`` reaches the params file as an integer): the
node reads them as numbers, with the bounds declared here and its own messages.
"""

from __future__ import annotations

from uwarm_core.params import NodeParams, Param, ParamGroup
from uwarm_ros.diagnostics import HEALTH

from .bag import COMPRESSIONS
from .bag.writer import CHUNK_SIZE

RECORDER = ParamGroup("the recorder (uwarm_tools.recorder_node)", (
    Param("output_dir", "str", "", "the run's directory, bags/<run>; required"),
    Param("run_name", "str", "", "the bag's name, <run>.mcap (empty: the output directory's name)"),
    Param("resume_after", "str", "", "non-empty: continue the run in output_dir after a recorder that ended so "
          "(its next file; the gap in the file's metadata: uwarm_tools.bag.parts); the launcher sets it on a "
          "restart. Empty: a new run, earlier files of the name removed"),
    Param("compression", "str", "zstd", "per chunk", choices=tuple(COMPRESSIONS)),
    Param("topics", "strs", (), "record only these topics (empty: every topic)"),
    Param("exclude", "strs", (), "never record these topics"),
    Param("discovery_period_s", "float", 0.1, "how often new topics are looked for [s]", lo=0.0, lo_open=True),
    Param("split_size_mb", "float", 0.0, "start a new file at this size (0: one file) [MiB]", lo=0.0),
    Param("split_duration_s", "float", 0.0, "start a new file after this much log time (0: one file) [s]",
          lo=0.0),
    Param("flush_period_s", "float", 0.5, "close the open chunk and fsync this often: what a kill -9 may lose [s]",
          lo=1e-3),
    Param("queue_size", "int", 10_000, "messages waiting for the writer thread; beyond it they are dropped and "
          "counted", lo=1),
    Param("chunk_size_kb", "int", CHUNK_SIZE // 1024, "a chunk is also closed at this size [KiB]", lo=1),
))

RECORDER_NODE = NodeParams("recorder_node", "every topic of the graph into one MCAP bag per run, rosbag2 layout",
                           (RECORDER, HEALTH))
