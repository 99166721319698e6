"""Raptor: a false-ceiling inspection robot and the laptop that plans its work."""

__version__ = "0.1.0"
