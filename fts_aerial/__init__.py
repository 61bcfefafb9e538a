"""fts_aerial: fault-tolerant control of a quadrotor with a cable-suspended payload."""

__version__ = '0.1.0'
