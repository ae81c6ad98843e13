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

from rprs.util.runtime import memo

from .laws import TS

# Draw everything at once up to this many numbers (8 bytes each); beyond, stream.
IN_MEMORY_NUMBERS = 40_000_000
OU_CHUNK = 1000  # steps per compiled call of the OU recursion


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


@memo
def _ou_chunk(chunk: int):
    """x_{k+1} = a x_k + step_k over ``chunk`` steps, compiled: (x0, steps, a) -> x_1..x_chunk."""
    import casadi as ca

    from rprs.dynamics import codegen

    x, step, a = ca.SX.sym("x", 6), ca.SX.sym("step", 6), ca.SX.sym("a")
    f = ca.Function("ou_step", [x, step, a], [a * x + step])
    run = f.mapaccum("ou_run", chunk, [0], [0])
    X0, S, A = ca.MX.sym("x0", 6), ca.MX.sym("steps", 6, chunk), ca.MX.sym("a")
    fn = ca.Function("ou_chunk", [X0, S, A], [run(X0, S, ca.repmat(A, 1, chunk))], ["x0", "steps", "a"], ["x"])
    return codegen.compile_library([fn], f"rprs_ou_{chunk}")[0]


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
        f = _ou_chunk(OU_CHUNK)
        out = np.empty((step.shape[1], 6))
        for a in range(0, step.shape[1], OU_CHUNK):
            m = min(OU_CHUNK, step.shape[1] - a)
            padded = np.zeros((6, OU_CHUNK))
            padded[:, :m] = step[:, a : a + m]
            xs = np.asarray(f(self._ou, padded, self.a))  # x_1..x_OU_CHUNK after this piece's steps
            out[a] = self._ou
            out[a + 1 : a + m] = xs[:, : m - 1].T
            self._ou = xs[:, m - 1].copy()
        return out


__all__ = ["Disturbances", "Noise"]
