"""MCAP bags in the layout rosbag2 writes (profile ``ros2``, ``ros2msg`` schemas, ``cdr``)."""

from fts_aerial.bag.errors import BagError

__all__ = ['BagError']
