"""Device protocols (RoboClaw, Marvelmind) and the transport seam. Never imports ``raptor``."""
