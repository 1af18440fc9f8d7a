"""Take a message together with its publisher's GID, and name the node behind a GID.

rclpy 7.1 (Jazzy, pinned in requirements/lock.txt) returns a message's info without
``publisher_gid`` (rclpy added it later, ros2/rclpy#1466), though rcl fills it in. So the take
goes to rcl itself, through ctypes on the library rclpy already loaded:
``rcl_take_serialized_message`` (the message info with the GID) and rclpy's own deserializer.
The GID is the DDS writer's: a second copy of the same node, under the same name, has another.
The structs below are rmw's (Jazzy: ``RMW_GID_STORAGE_SIZE`` 16); tests/test_writer.py checks a
taken GID against the graph's ``endpoint_gid`` of its publisher, so an ABI change fails there.
"""

from __future__ import annotations

import ctypes
import os
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message

GID_SIZE = 16  # rmw/types.h RMW_GID_STORAGE_SIZE (Jazzy)
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # nothing to take


class _Allocator(ctypes.Structure):  # rcutils_allocator_t
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _Bytes(ctypes.Structure):  # rcutils_uint8_array_t = rmw_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


def _libs() -> tuple[Any, Any]:
    # RTLD_NOLOAD: the copies rclpy loaded (importing rclpy.node above loaded them), never others.
    rcl = ctypes.CDLL("librcl.so", mode=os.RTLD_NOLOAD)
    rcutils = ctypes.CDLL("librcutils.so", mode=os.RTLD_NOLOAD)
    rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Bytes),
                                                ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
    rcl.rcl_take_serialized_message.restype = ctypes.c_int32
    rcutils.rcutils_get_default_allocator.restype = _Allocator
    rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Bytes), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
    rcutils.rcutils_uint8_array_init.restype = ctypes.c_int32
    rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Bytes)]
    rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int32
    return rcl, rcutils


class GidTaker:
    """Takes from one rclpy subscription: ``take()`` -> (message, publisher GID) or None when empty.

    One buffer, reused (rcl grows it to the largest message); call from one thread at a time."""

    def __init__(self, sub: Any) -> None:
        self.sub = sub
        self._rcl, self._rcutils = _libs()
        self._buf = _Bytes()
        alloc = self._rcutils.rcutils_get_default_allocator()
        if self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 256, ctypes.byref(alloc)) != RCL_RET_OK:
            raise MemoryError("rcutils_uint8_array_init failed")
        self._info = _MessageInfo()

    def take(self) -> tuple[Any, bytes] | None:
        with self.sub.handle:
            ret = self._rcl.rcl_take_serialized_message(ctypes.c_void_p(self.sub.handle.pointer),
                                                         ctypes.byref(self._buf), ctypes.byref(self._info), None)
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != RCL_RET_OK:
            raise RuntimeError(f"rcl_take_serialized_message on {self.sub.topic_name} failed: rcl_ret {ret}")
        raw = ctypes.string_at(self._buf.buffer, self._buf.buffer_length)
        return deserialize_message(raw, self.sub.msg_type), bytes(self._info.publisher_gid.data)

    def close(self) -> None:
        if self._buf.buffer:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buf))


def publisher_nodes(node: Node, topic: str) -> dict[bytes, str]:
    """GID -> the fully qualified name of the node that owns that publisher of ``topic`` (the graph's
    view: a publisher whose node announcement has not arrived yet is missing)."""
    out: dict[bytes, str] = {}
    for info in node.get_publishers_info_by_topic(topic):
        ns = info.node_namespace.rstrip("/")
        out[bytes(info.endpoint_gid[:GID_SIZE])] = f"{ns}/{info.node_name}"
    return out


def own_gid(publisher: Any) -> bytes:
    """The GID of one of this process's publishers (what its subscribers take with each message):
    ``rmw_get_gid_for_publisher`` on the publisher's rmw handle, from the rmw library rcl loaded
    (this environment's rcl links rmw_fastrtps_cpp directly)."""
    rcl = ctypes.CDLL("librcl.so", mode=os.RTLD_NOLOAD)
    rmw = ctypes.CDLL("librmw_fastrtps_cpp.so", mode=os.RTLD_NOLOAD)
    rcl.rcl_publisher_get_rmw_handle.argtypes = [ctypes.c_void_p]
    rcl.rcl_publisher_get_rmw_handle.restype = ctypes.c_void_p
    rmw.rmw_get_gid_for_publisher.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Gid)]
    rmw.rmw_get_gid_for_publisher.restype = ctypes.c_int32
    gid = _Gid()
    with publisher.handle:
        handle = rcl.rcl_publisher_get_rmw_handle(ctypes.c_void_p(publisher.handle.pointer))
        ret = rmw.rmw_get_gid_for_publisher(ctypes.c_void_p(handle), ctypes.byref(gid)) if handle else -1
    if ret != RCL_RET_OK:
        raise RuntimeError(f"rmw_get_gid_for_publisher on {publisher.topic_name} failed: rmw_ret {ret}")
    return bytes(gid.data)
