"""What the device tasks hand the control core: one frozen record per kind of measurement.

Every record carries ``t_s``, when the quantity was measured (host time, through the device's
clock aligner), and ``rx_t_s``, when its bytes were received (the transport's stamp, what a
capture records): a tick uses only what it could have known at its nominal time.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class BeaconFix:
    """A Marvelmind position fix of the beacon antenna (not of the robot's centre)."""

    t_s: float
    x_m: float
    y_m: float
    rx_t_s: float


@dataclass(frozen=True)
class ImuRate:
    """The gyro's yaw rate; ``device_time_s`` pairs it with the fused heading of the same
    sample."""

    t_s: float
    yaw_rate_rad_s: float
    device_time_s: float
    rx_t_s: float


@dataclass(frozen=True)
class ImuHeading:
    """The device's fused yaw (queued only when the estimator uses it)."""

    t_s: float
    yaw_rad: float
    device_time_s: float
    rx_t_s: float


Measurement = BeaconFix | ImuRate | ImuHeading
