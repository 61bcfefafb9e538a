"""The only place that knows message layouts: core objects <-> ROS 2 messages (``ros``) and,
later, MAVLink frames. Frames are converted here once, at the edge."""
