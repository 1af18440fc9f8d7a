"""live_node's transforms (uwarm_tools.live_frames' trees): the ROS readers and the SDK's channels.

- ``/robot_description`` is read from the start (reliable, latched, depth 1: one message), and its
  URDF gives the chain; a later description (a plant restarted with other limits) replaces it;
- each tree's positions are read while a client is subscribed to its FrameTransforms channel, with
  the relay's best-effort reader (``reader_qos``), so a publisher never waits on the bridge;
- where ``tf2_msgs`` is importable (a ROS install from apt; not the PyPI wheels), the measured tree
  also goes out as robot_state_publisher sends it: the fixed joints once on ``/tf_static``
  (latched), the moving ones on ``/tf`` at each joint state's stamp, and the positions are then
  read always. That path is not exercised by the tests here (no tf2_msgs in this environment).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import foxglove
from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from uwarm_core.names import ROBOT_DESCRIPTION, TF, TF_STATIC
from uwarm_core.urdf import Chain, Transform, from_xml
from uwarm_ros.rosutil import LATCHED_QOS

from . import live, live_frames
from .bag import msgdefs


def reader_qos(rq: live.RelayQos) -> QoSProfile:
    """The bridge's DDS reader for a relay decision (uwarm_tools.live.relay_qos)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=rq.depth,
                      reliability=ReliabilityPolicy.RELIABLE if rq.reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if rq.latched else DurabilityPolicy.VOLATILE)


def _sdk(transforms: Sequence[Transform], sec: int, nanosec: int) -> FrameTransforms:
    stamp = Timestamp(sec, nanosec)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=stamp, parent_frame_id=t.parent, child_frame_id=t.child,
                       translation=Vector3(x=t.translation[0], y=t.translation[1], z=t.translation[2]),
                       rotation=Quaternion(x=t.rotation[0], y=t.rotation[1], z=t.rotation[2], w=t.rotation[3]))
        for t in transforms])


class _RosTf:
    """/tf and /tf_static as robot_state_publisher publishes them (tf2_msgs/TFMessage)."""

    def __init__(self, node: Node, tf_message: Any, transform_stamped: Any) -> None:
        self.node, self.msg, self.stamped = node, tf_message, transform_stamped
        self.tf = node.create_publisher(tf_message, TF, 100)
        self.tf_static = node.create_publisher(tf_message, TF_STATIC, LATCHED_QOS)

    def _message(self, transforms: Sequence[Transform], stamp: Any) -> Any:
        out = []
        for t in transforms:
            s = self.stamped()
            s.header.stamp, s.header.frame_id, s.child_frame_id = stamp, t.parent, t.child
            s.transform.translation.x, s.transform.translation.y, s.transform.translation.z = t.translation
            r = s.transform.rotation
            r.x, r.y, r.z, r.w = t.rotation
            out.append(s)
        return self.msg(transforms=out)

    def static(self, chain: Chain) -> None:
        self.tf_static.publish(self._message(live_frames.static_frames(chain), self.node.get_clock().now().to_msg()))

    def moving(self, chain: Chain, msg: Any) -> None:
        frames = live_frames.moving_frames(chain, msg.name, msg.position)
        if frames is not None:
            self.tf.publish(self._message(frames, msg.header.stamp))


def _ros_tf(node: Node) -> _RosTf | None:
    try:
        from geometry_msgs.msg import TransformStamped
        from tf2_msgs.msg import TFMessage
    except ImportError:  # the PyPI wheels have no tf2_msgs: the FrameTransforms channels only
        return None
    return _RosTf(node, TFMessage, TransformStamped)


class LiveFrames:
    """The trees' channels and readers; ``client_change`` from the SDK's threads, ``apply`` from the executor."""

    def __init__(self, node: Node, context: foxglove.Context, now_ns: Callable[[], int]) -> None:
        self.node, self.now_ns = node, now_ns
        self.chain: Chain | None = None
        self.ros_tf = _ros_tf(node)
        self._lock = threading.Lock()
        self._trees = {t.channel: t for t in live_frames.TREES}
        self._channels = {t.channel: FrameTransformsChannel(t.channel, context=context) for t in live_frames.TREES}
        self._clients: dict[str, set[int]] = {t.channel: set() for t in live_frames.TREES}
        self._readers: dict[str, Any] = {}
        node.create_subscription(String, ROBOT_DESCRIPTION, self._on_description, LATCHED_QOS)

    def owns(self, channel: str) -> bool:
        return channel in self._trees

    def client_change(self, channel: str, client_id: int, subscribed: bool) -> None:
        with self._lock:
            (self._clients[channel].add if subscribed else self._clients[channel].discard)(client_id)

    def apply(self) -> None:
        """Make or drop each tree's reader as its channel's clients (and /tf) need it."""
        with self._lock:
            wanted = {c for c, clients in self._clients.items() if clients}
        if self.ros_tf is not None:
            wanted.add(live_frames.MEASURED.channel)
        log = self.node.get_logger()
        for channel, tree in self._trees.items():
            reader = self._readers.get(channel)
            if (channel in wanted) == (reader is not None):
                continue
            if reader is not None:
                self.node.destroy_subscription(self._readers.pop(channel))
                log.info(f"{channel}: no client left, {tree.source} reader dropped")
                continue
            types = dict(self.node.get_topic_names_and_types()).get(tree.source)
            if not types:
                continue  # no publisher yet: the next discovery tries again
            self._readers[channel] = self.node.create_subscription(
                msgdefs.import_message_class(types[0]), tree.source, lambda msg, t=tree: self._on_positions(t, msg),
                reader_qos(live.relay_qos(tree.source, [])))
            log.info(f"{channel}: the links' transforms from {tree.source}")

    def _on_description(self, msg: String) -> None:
        try:
            chain = from_xml(msg.data)
        except ValueError as exc:
            self.node.get_logger().error(f"{ROBOT_DESCRIPTION}: {exc}; no transforms until a valid one comes")
            return
        self.chain = chain
        self.node.get_logger().info(f"{ROBOT_DESCRIPTION}: joints {', '.join(chain.moving)} (root {chain.root})")
        if self.ros_tf is not None:
            self.ros_tf.static(chain)

    def _on_positions(self, tree: live_frames.Tree, msg: Any) -> None:
        chain = self.chain
        if chain is None:
            return  # no description yet: nothing to compute the links with
        frames = live_frames.frames(chain, msg.name, msg.position, tree.prefix)
        if frames is None:
            self.node.get_logger().warning(f"{tree.source}: joints {list(msg.name)} are not the description's "
                                           f"{list(chain.moving)}: no transforms", throttle_duration_sec=5.0)
            return
        stamp = msg.header.stamp
        self._channels[tree.channel].log(_sdk(frames, stamp.sec, stamp.nanosec), log_time=self.now_ns())
        if self.ros_tf is not None and tree is live_frames.MEASURED:
            self.ros_tf.moving(chain, msg)
