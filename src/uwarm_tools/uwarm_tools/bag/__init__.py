"""MCAP bags in the rosbag2 (Jazzy) layout, written and read without ROS.

Modules: common (constants, errors, message tuples), qos (offered QoS as rosbag2 writes it),
writer (BagWriter), reader (scanner, recovery, iterators, decoding), summary (what a bag holds).
This package's names below are the API the rest of uwarm uses.

Layout written, as rosbag2_storage_mcap (Jazzy, bag metadata version 9) does it:

* Header profile ``ros2``.
* One Schema per type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the complete
  definition from :mod:`uwarm_tools.bag.msgdefs`.
* One Channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (the
  YAML string ``serialize_rclcpp_qos_vector`` makes: a block sequence of maps with v9 policy
  names such as ``reliable``/``keep_last``) and ``topic_type_hash``.
* Chunked, compressed per chunk (zstd by default; lz4 or none).
* A Metadata record named ``rosbag2`` with the single key ``serialized_metadata``: the YAML
  of ``rosbag2_storage::BagMetadata`` (v9), which carries ``ros_distro`` (Jazzy moved it
  there from the separate ``ROS_DISTRO`` key Humble/Iron backports used).
* Split on request (size and/or duration): files ``<run>_0.mcap``, ``<run>_1.mcap``, ... as
  rosbag2 names them, every file self-contained (all schemas and channels), and the bag's
  ``metadata.yaml`` listing them. Unsplit bags keep the single ``<run>.mcap``.

Crash safety is the writer's :meth:`BagWriter.flush`: it closes the open chunk and fsyncs, so a
``kill -9`` loses at most what came after the last flush (the recorder flushes on a timer).

Reading walks the records itself instead of trusting the summary, so that a truncated or
damaged file (a killed recorder leaves one) is read up to the damage, and the error names the
byte offset and record. ``recover=True`` turns that error into an entry of a ``damage`` list
and, for a chunk whose framing is intact but whose content is not, skips it and reads on.
Messages inside chunks are parsed by hand (struct on the decompressed bytes): mcap's
record objects cost several microseconds each, which an hour-long bag cannot afford.
CDR is decoded with ``mcap_ros2``'s dynamic decoder (or :mod:`uwarm_tools.bag.cdr`'s fast path),
so reports need no ROS installation.
"""

from .common import COMPRESSIONS, BagDamageError, BagError, BagMessage, RawMessage
from .qos import normalize_qos, parse_qos_yaml, qos_yaml
from .reader import MessageDecoder, bag_files, bag_size, iter_raw, iter_records, read_messages
from .summary import TopicInfo, bag_summary, bag_topics
from .writer import BagWriter, split_file_name

__all__ = ["COMPRESSIONS", "BagDamageError", "BagError", "BagMessage", "BagWriter", "MessageDecoder", "RawMessage",
           "TopicInfo", "bag_files", "bag_size", "bag_summary", "bag_topics", "iter_raw", "iter_records",
           "normalize_qos", "parse_qos_yaml", "qos_yaml", "read_messages", "split_file_name"]
