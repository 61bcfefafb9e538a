"""Offline closed-loop simulation: scenarios, the 1 kHz plant loop, batch runs."""
