"""Map a device's timestamps to host (event-loop) time, so a late fix is fused when it was taken.

A Marvelmind fix carries the device's time of the ultrasound emission; the host only knows when
the frame arrived. ``rx − device_t`` is the clock offset plus the delay from emission to arrival
(≈ 60 ms at 16 Hz plus USB and scheduling jitter, never less than the processing latency). Its
lower envelope over a window is therefore the offset plus the *smallest* delay: jitter only ever
adds. The envelope is a line (offset and drift between the two crystals) fitted through the
per-bucket minima and shifted down onto them. The configured ``latency_s`` — the part of the
delay the timestamps cannot reveal, the device's own emission-to-send time — is subtracted.

A jump of ``rx − device_t`` by more than ``reset_threshold_s`` from the envelope (the device
rebooted, its counter wrapped, the stream was replaced) restarts the alignment; counted.
"""

from __future__ import annotations

import math
from collections import deque


class DeviceClockAligner:
    def __init__(self, latency_s: float = 0.060, window_s: float = 30.0, bucket_s: float = 1.0,
                 reset_threshold_s: float = 0.5) -> None:
        if not (0.0 <= latency_s < 10.0):
            raise ValueError(f"latency_s must be in [0, 10) s, got {latency_s!r}")
        if not (0.0 < bucket_s < window_s):
            raise ValueError(f"need 0 < bucket_s < window_s, got {bucket_s!r}, {window_s!r}")
        if not reset_threshold_s > 0.0:
            raise ValueError(f"reset_threshold_s must be > 0, got {reset_threshold_s!r}")
        self.latency_s = latency_s
        self.window_s = window_s
        self.bucket_s = bucket_s
        self.reset_threshold_s = reset_threshold_s
        self._buckets: deque[list[float]] = deque()  # [bucket_id, rx_of_min, min_delta]
        self._a = 0.0
        self._b = 0.0
        self._ref = 0.0
        self.samples = 0
        self.resets = 0

    @property
    def drift_ppm(self) -> float:
        """Estimated rate difference of the host clock against the device clock, in ppm."""
        return self._b * 1e6

    def offset_s(self, rx_t_s: float) -> float:
        """host − device time (including the smallest arrival delay) at ``rx_t_s``."""
        return self._a + self._b * (rx_t_s - self._ref)

    def to_host(self, device_t_s: float, rx_t_s: float) -> float:
        """Host time at which the device took the measurement stamped ``device_t_s``."""
        if not (math.isfinite(device_t_s) and math.isfinite(rx_t_s)):
            raise ValueError(f"timestamps must be finite, got {device_t_s!r}, {rx_t_s!r}")
        delta = rx_t_s - device_t_s
        if self._buckets and abs(delta - self.offset_s(rx_t_s)) > self.reset_threshold_s:
            self._buckets.clear()
            self.resets += 1
        self.samples += 1
        bucket = math.floor(rx_t_s / self.bucket_s)
        changed = True
        if self._buckets and self._buckets[-1][0] == bucket:
            if delta < self._buckets[-1][2]:
                self._buckets[-1][1:] = [rx_t_s, delta]
            else:
                changed = False
        else:
            self._buckets.append([bucket, rx_t_s, delta])
        while self._buckets[0][1] < rx_t_s - self.window_s:
            self._buckets.popleft()
            changed = True
        if changed:  # the fit is a function of the buckets alone
            self._fit()
        return device_t_s + self.offset_s(rx_t_s) - self.latency_s

    def _fit(self) -> None:
        pts = [(b[1], b[2]) for b in self._buckets]
        self._ref = pts[-1][0]
        slope = 0.0
        if len(pts) >= 3 and pts[-1][0] - pts[0][0] >= 2.0 * self.bucket_s:
            n = len(pts)
            mx = sum(p[0] for p in pts) / n
            my = sum(p[1] for p in pts) / n
            sxx = sum((p[0] - mx) ** 2 for p in pts)
            slope = sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx
        self._b = slope
        self._a = min(d - slope * (rx - self._ref) for rx, d in pts)
