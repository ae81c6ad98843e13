"""SPEC section 5's disturbances, drawn so that a seed means the same run everywhere, at any length.

One Generator ``numpy.random.default_rng(seed)`` draws standard normals of shape (6, N)
for the mu noise, the mu_dot noise, the process noise and the Ornstein-Uhlenbeck
innovations, in that order, whatever is switched off. ``Noise`` hands them out chunk by
chunk. For a run too long to hold in memory it first walks the stream once and keeps
the generator's state at the start of every chunk of every row, so a streamed run gets
exactly the numbers an in-memory run of the same seed would.

The OU recursion x_{k+1} = a x_k + sigma sqrt(1 - a^2) n_k (x_0 = 0) runs compiled,
one call a chunk, carrying x from chunk to chunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .laws import TS

# Draw everything at once up to this many numbers (8 bytes each); beyond, stream.
IN_MEMORY_NUMBERS = 40_000_000


@dataclass(frozen=True)
class Disturbances:
    """SPEC section 5: noise and the external disturbance, each switchable; sigmas per axis (SI)."""

    measurement: bool = True
    process: bool = True
    external: bool = True
    sigma_mu: tuple = (1e-5,) * 3 + (1e-4,) * 3
    sigma_dmu: tuple = (1e-4,) * 3 + (1e-3,) * 3
    sigma_process: tuple = (0.05,) * 3 + (0.0005,) * 3
    sigma_external: tuple = (0.5,) * 3 + (0.005,) * 3
    correlation_time: float = 5.0  # s, of the Ornstein-Uhlenbeck external disturbance

    @staticmethod
    def off() -> Disturbances:
        return Disturbances(False, False, False)

    @property
    def any(self) -> bool:
        return self.measurement or self.process or self.external

    def draw(self, seed: int, n: int, Ts: float = TS):
        """Measurement noise on mu and dmu, and the effort disturbance, each (n, 6), in memory."""
        src = Noise(self, seed, n, n, Ts)
        return src.chunk(0, n)


def _ou_run(x0: np.ndarray, steps: np.ndarray, a: float) -> np.ndarray:
    """x_{k+1} = a x_k + step_k from x0 (6,) over steps (6, m): x_1..x_m (6, m).

    scipy's first-order filter computes exactly a x_k + step_k (its other coefficients are 1 and 0), so
    the values are the recursion's own, bit for bit, at a C loop's speed.
    """
    from scipy.signal import lfilter

    return lfilter([1.0], [1.0, -a], steps, axis=1, zi=(a * x0)[:, None])[0]


class Noise:
    """The disturbances of one run, chunk by chunk: (mu noise, dmu noise, effort disturbance), each (m, 6)."""

    def __init__(self, dist: Disturbances, seed: int, n: int, chunk: int, Ts: float = TS):
        self.dist, self.n, self.chunk_len, self.Ts = dist, n, chunk, Ts
        self.a = math.exp(-Ts / dist.correlation_time)
        self._ou = np.zeros(6)  # x at the start of the next chunk
        self._next = 0
        self._arrays = None
        self._states = None
        if not dist.any:
            return
        rng = np.random.default_rng(seed)
        if 24 * n <= IN_MEMORY_NUMBERS:
            self._arrays = [rng.standard_normal((6, n)) for _ in range(4)]
            return
        # One pass over the stream: the generator's state where each chunk of each row begins.
        bg = rng.bit_generator
        self._rng, self._states = rng, []
        for _block in range(4):
            for _row in range(6):
                row_states = []
                for a in range(0, n, chunk):
                    row_states.append(bg.state)
                    rng.standard_normal(min(chunk, n - a))
                self._states.append(row_states)

    def _normals(self, a: int, b: int) -> list[np.ndarray]:
        """The four (6, b - a) blocks of standard normals for samples a..b-1."""
        if self._arrays is not None:
            return [x[:, a:b] for x in self._arrays]
        c = a // self.chunk_len
        if a % self.chunk_len or (b != self.n and b - a != self.chunk_len):
            raise ValueError("a streamed run reads its noise chunk by chunk")
        out = []
        for block in range(4):
            rows = []
            for row in range(6):
                self._rng.bit_generator.state = self._states[6 * block + row][c]
                rows.append(self._rng.standard_normal(b - a))
            out.append(np.stack(rows))
        return out

    def chunk(self, a: int, b: int):
        """mu noise, dmu noise and the effort disturbance (process + OU) for samples a..b-1, each (b - a, 6).

        Chunks must be read in order (the OU state carries from one to the next).
        """
        m = b - a
        z = np.zeros((m, 6))
        if not self.dist.any:
            return z, z.copy(), z.copy()
        if a != self._next:
            raise ValueError(f"noise chunks are read in order: expected sample {self._next}, got {a}")
        self._next = b
        n_mu, n_dmu, n_proc, n_ou = self._normals(a, b)
        d = self.dist
        mu = (np.asarray(d.sigma_mu)[:, None] * n_mu).T if d.measurement else z
        dmu = (np.asarray(d.sigma_dmu)[:, None] * n_dmu).T if d.measurement else z.copy()
        dist = (np.asarray(d.sigma_process)[:, None] * n_proc).T if d.process else z.copy()
        if d.external:
            step = np.asarray(d.sigma_external)[:, None] * math.sqrt(1 - self.a * self.a) * n_ou
            dist = dist + self._ou_values(step)
        return mu, dmu, dist

    def _ou_values(self, step: np.ndarray) -> np.ndarray:
        """OU values at the chunk's samples (m, 6), from the carried state; advances it."""
        m = step.shape[1]
        out = np.empty((m, 6))
        if not m:
            return out
        xs = _ou_run(self._ou, step, self.a)  # x_1..x_m after this chunk's steps
        out[0] = self._ou
        out[1:] = xs[:, : m - 1].T
        self._ou = xs[:, m - 1].copy()
        return out


__all__ = ["Disturbances", "Noise"]
