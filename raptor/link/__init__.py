"""Zenoh links between the robot, the laptop's planner service and the operator's tools.

``config`` builds every Zenoh session configuration, ``keys`` names the key expressions,
``codec`` turns payloads into checked dicts and back (pure, no I/O), ``robot`` is the robot-side
link, ``planner_service``, ``ctl`` and ``router`` are the laptop-side commands. See docs/link.md.
"""
