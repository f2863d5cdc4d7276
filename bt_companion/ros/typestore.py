"""ROS 2 Jazzy message types without a ROS install (rosbags' typestore), and their CDR bytes.

Why one set of message objects: what the robot shows (markers, the reasoner's picture, the
tree's status) and what the simulator sends (clouds, odometry, clock) go both into rosbag2
files, written by the pure-Python ``rosbags`` library, and onto the wire, where rclpy
publishes the same CDR bytes (``Publisher.publish`` takes serialized messages). Each message
is built once, by code that needs no rclpy, and is tested without a ROS graph.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Jazzy typestore (built once: it holds a few hundred message classes)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def msg_type(name: str) -> Any:
    """The message class of a ROS type name such as ``sensor_msgs/msg/PointCloud2``."""
    return typestore().types[name]


def rclpy_class(name: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type``, imported by name: only where rclpy runs, and for
    packages the PyPI wheels may lack (the caller says what to do then)."""
    import importlib

    package, _, type_name = name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), type_name)


def serialize(msg: Any, name: str) -> bytes:
    """CDR bytes of ``msg`` (type ``name``), as rclpy and rosbag2 carry them."""
    return bytes(typestore().serialize_cdr(msg, name))


def deserialize(data: bytes | memoryview, name: str) -> Any:
    """The message of type ``name`` in CDR ``data``."""
    return typestore().deserialize_cdr(bytes(data), name)


__all__ = ["deserialize", "msg_type", "rclpy_class", "serialize", "typestore"]
