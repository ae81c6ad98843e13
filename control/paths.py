"""Reference paths with analytic velocity and acceleration (SPEC section 6).

A path maps times t (s) to (mu_r, dmu_r, ddmu_r), each of shape (len(t), 6), SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Circle:
    """Eq. 33: a tilted circle with swinging orientation.

    x = 0.05 cos wt, y = 0.05 sin wt, z = 0.15 + 0.05 cos wt; alpha, beta, gamma =
    (22.5, 15, 45) deg x scale x sin wt.
    """

    omega: float = 0.1  # rad/s
    orientation_scale: float = 1.0
    duration: float = 100.0  # s

    name = "circle"

    def __post_init__(self):
        if not (math.isfinite(self.omega) and self.omega > 0):
            raise ValueError(f"circle: omega must be positive (rad/s), got {self.omega}")
        if not (math.isfinite(self.orientation_scale) and self.orientation_scale >= 0):
            raise ValueError(f"circle: orientation scale must be non-negative, got {self.orientation_scale}")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        w = self.omega
        c, s = np.cos(w * t), np.sin(w * t)
        amp = np.radians([22.5, 15.0, 45.0]) * self.orientation_scale
        mu = np.stack([0.05 * c, 0.05 * s, 0.15 + 0.05 * c, *(a * s for a in amp)], axis=-1)
        dmu = np.stack([-0.05 * w * s, 0.05 * w * c, -0.05 * w * s, *(a * w * c for a in amp)], axis=-1)
        ddmu = np.stack([-0.05 * w * w * c, -0.05 * w * w * s, -0.05 * w * w * c,
                         *(-a * w * w * s for a in amp)], axis=-1)
        return mu, dmu, ddmu


# Eqs. 34-37 with the 4.8e-4 correction: c(tau) = a2 tau^2 - a3 tau^3 rises by 0.1 m over 25 s.
A2, A3, SEGMENT = 4.8e-4, 1.28e-5, 25.0


def _cubic(tau):
    """c, c', c'' of the rising cubic, held flat outside [0, 25 s]."""
    tau = np.clip(tau, 0.0, SEGMENT)
    inside = (tau > 0) & (tau < SEGMENT)
    c = A2 * tau**2 - A3 * tau**3
    dc = np.where(inside, 2 * A2 * tau - 3 * A3 * tau**2, 0.0)
    ddc = np.where(inside, 2 * A2 - 6 * A3 * tau, 0.0)
    return c, dc, ddc


@dataclass(frozen=True)
class Polygon:
    """Eqs. 34-37: a square in xy with z steps, cubic blends, zero orientation; run 120 s.

    y rises on 0-25 s, x rises on 25-50 s, y falls on 50-75 s, x falls on 75-100 s; z
    rises 0.05 -> 0.15 m on 25-50 s and falls on 75-100 s; then holds.
    """

    duration: float = 120.0

    name = "polygon"

    def __call__(self, t):
        t = np.asarray(t, dtype=float)

        def seg(t0):
            return _cubic(t - t0)

        up_y, up_x, down_y, down_x = seg(0.0), seg(25.0), seg(50.0), seg(75.0)
        mu = np.zeros(t.shape + (6,))
        dmu, ddmu = np.zeros_like(mu), np.zeros_like(mu)
        for k in range(3):
            # x = -0.05 + (rise at 25) - (fall at 75); y = -0.05 + (rise at 0) - (fall at 50); z likewise.
            plus, minus, base = {0: (up_x, down_x, -0.05), 1: (up_y, down_y, -0.05), 2: (up_x, down_x, 0.05)}[k]
            mu[..., k] = base + plus[0] - minus[0]
            dmu[..., k] = plus[1] - minus[1]
            ddmu[..., k] = plus[2] - minus[2]
        return mu, dmu, ddmu


@dataclass(frozen=True)
class Sampled:
    """A path given as samples at the control period: mu_r, dmu_r, ddmu_r arrays of shape (N, 6)."""

    mu: np.ndarray
    dmu: np.ndarray
    ddmu: np.ndarray
    Ts: float = 1e-3
    name: str = "sampled"

    @property
    def duration(self) -> float:
        return (len(self.mu) - 1) * self.Ts

    def __call__(self, t):
        k = np.clip(np.rint(np.asarray(t) / self.Ts).astype(int), 0, len(self.mu) - 1)
        return self.mu[k], self.dmu[k], self.ddmu[k]

    @staticmethod
    def constant(mu, duration: float, Ts: float = 1e-3) -> "Sampled":
        n = int(round(duration / Ts)) + 1
        m = np.tile(np.asarray(mu, dtype=float), (n, 1))
        return Sampled(m, np.zeros_like(m), np.zeros_like(m), Ts, "constant")


def path(name: str, omega: float = 0.1, orientation_scale: float = 1.0):
    if name == "circle":
        return Circle(omega, orientation_scale)
    if name == "polygon":
        return Polygon()
    raise ValueError(f"unknown path {name!r}; choose circle or polygon")
