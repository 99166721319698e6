"""Pose estimation: a filterpy EKF fusing wheel encoders, gyro and beacon (docs/estimation.md)."""

from raptor.estimation.clock_align import DeviceClockAligner
from raptor.estimation.config import EkfConfig, HeadingMode
from raptor.estimation.ekf import Estimate, Health, PoseEstimator

__all__ = ["DeviceClockAligner", "EkfConfig", "Estimate", "HeadingMode", "Health",
           "PoseEstimator"]
