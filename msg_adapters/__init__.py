"""The only place that knows message layouts.

Core objects <-> ROS 2 messages (``ros``), their serialized CDR on the control path (``cdr``)
and MAVLink frames (``mavlink``). Frames are converted here once, at the edge.
"""
