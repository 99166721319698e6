"""RoboClaw packet-serial driver: a pure codec, an asyncio client and a simulated controller.

``drivers.roboclaw.sim`` (the simulator) is imported on its own so that
``python -m drivers.roboclaw.sim`` runs it cleanly.
"""
