"""The only place that knows message layouts.

Core objects <-> ROS 2 messages (``ros``) and MAVLink frames. Frames are converted here once, at
the edge.
"""
