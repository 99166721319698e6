"""The robot runtime: supervisor, device tasks, control loop, safety, systemd notify."""
