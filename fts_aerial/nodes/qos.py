"""QoS and message types of the topic contract (docs/design.md section 4) for rclpy."""

from __future__ import annotations

import importlib
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fts_aerial.topics import TOPICS, QosSpec

__all__ = ['message_type', 'qos_profile', 'topic_qos']


def message_type(type_name: str) -> Any:
    """Resolve 'geometry_msgs/msg/PoseStamped' to its Python message class.

    ImportError, AttributeError or ValueError when there is none.
    """
    pkg, kind, name = type_name.split('/')
    if kind != 'msg':
        raise ValueError(f'{type_name} is not a message type')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def qos_profile(spec: QosSpec, depth: int | None = None) -> QoSProfile:
    """rclpy QoS from a :class:`QosSpec` (optionally with a deeper history)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth if depth is not None else spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == 'reliable'
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == 'transient_local'
        else DurabilityPolicy.VOLATILE)


def topic_qos(name: str, depth: int | None = None) -> QoSProfile:
    """The contract QoS of topic ``name``."""
    return qos_profile(TOPICS[name].qos, depth)
