"""A :class:`~fts_aerial.core.viz.VizFrame` as the messages 3D viewers draw.

``/tf`` (``tf2_msgs/msg/TFMessage``), ``/fts/viz/markers``
(``visualization_msgs/msg/MarkerArray``), ``/fts/viz/path`` and ``/fts/viz/payload_path``
(``nav_msgs/msg/Path``, packed by :func:`msg_adapters.cdr.path_cdr`), all in the contract's
``world`` frame (world ENU, m). The live ``viz`` node and ``fts-sim --mcap`` both build them
here.
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from fts_aerial.core.viz import WORLD, MarkerSpec, VizFrame
from msg_adapters.cdr import path_cdr
from msg_adapters.ros import ns_to_time

__all__ = ['tf_msg', 'markers_msg', 'viz_payloads', 'VIZ_TOPICS']

#: the topics :func:`viz_messages` fills, in its order
VIZ_TOPICS = ('/tf', '/fts/viz/markers', '/fts/viz/path', '/fts/viz/payload_path')

_KIND = {'arrow': Marker.ARROW, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER,
         'line_strip': Marker.LINE_STRIP, 'line_list': Marker.LINE_LIST,
         'text': Marker.TEXT_VIEW_FACING}


def tf_msg(frame: VizFrame) -> Any:
    """The frame's transforms as one TFMessage, each stamped with the pose it draws."""
    from tf2_msgs.msg import TFMessage  # the ROS installation's, or vendor/tf2_msgs's build
    out = []
    for t in frame.transforms:
        m = TransformStamped()
        m.header.stamp = ns_to_time(t.stamp_ns)
        m.header.frame_id = t.parent
        m.child_frame_id = t.child
        m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = \
            (float(v) for v in t.translation_m)
        q = m.transform.rotation
        q.w, q.x, q.y, q.z = (float(v) for v in t.rotation_wxyz)
        out.append(m)
    return TFMessage(transforms=out)


def _marker(spec: MarkerSpec, stamp: Any) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = WORLD
    m.ns, m.id, m.type, m.action = spec.ns, spec.id, _KIND[spec.kind], Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in spec.position)
    q = m.pose.orientation
    q.w, q.x, q.y, q.z = (float(v) for v in spec.orientation_wxyz)
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in spec.scale)
    m.color = ColorRGBA(r=spec.color[0], g=spec.color[1], b=spec.color[2], a=spec.color[3])
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in spec.points]
    m.text = spec.text
    m.frame_locked = False
    return m


def markers_msg(frame: VizFrame) -> MarkerArray:
    """The frame's markers (each replaces its namespace and id's previous one)."""
    stamp = ns_to_time(frame.stamp_ns)
    return MarkerArray(markers=[_marker(s, stamp) for s in frame.markers])


def viz_payloads(frame: VizFrame, *, paths: bool = True) -> list[tuple[str, bytes]]:
    """(topic, CDR payload) of the viz topics for ``frame``, in :data:`VIZ_TOPICS`'s order.

    ``paths`` False leaves the two tracks out (the node sends them at a lower rate).
    """
    from rclpy.serialization import serialize_message
    out = [('/tf', serialize_message(tf_msg(frame))),
           ('/fts/viz/markers', serialize_message(markers_msg(frame)))]
    if paths:
        out += [('/fts/viz/path', path_cdr(frame.stamp_ns, WORLD, frame.vehicle_track)),
                ('/fts/viz/payload_path', path_cdr(frame.stamp_ns, WORLD, frame.payload_track))]
    return out
