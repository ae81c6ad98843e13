"""Closed-loop simulation of CTC, PCWO and PC on the task-space plant (SPEC sections 4-5).

The whole control step (measurement, controller, integrators, observer, and one RK4
plant step of Ts with the effort held) is one CasADi function. ``mapaccum`` runs it
over chunks of steps, compiled to C; Python only feeds precomputed references and
noise, and checks the guard between chunks.

The three controllers are one law with different gains,

    a     = ddmu_r + K_P e + K_D de + 2 Lam de + Lam^2 e + K xi + Gamma Z
    tau_c = M^(mu) a + C^(mu, dmu) dmu + g^(mu),   xi = de + 2 Lam e + Lam^2 E,

CTC: K_P, K_D only; PCWO: K, Lam; PC: K, Lam, Gamma. So one compiled function serves
every controller, gain sweep, estimate and payload.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
from scipy.signal import lfilter

from dynamics import codegen
from dynamics import kinematics as kin
from dynamics.model import symbolic_functions
from dynamics.params import DESIGNS, TABLE2, Friction, Geometry, Inertia, ReachLimits

CONTROLLERS = ("ctc", "pcwo", "pc")
TS = 1e-3  # s, control period


@dataclass(frozen=True)
class Gains:
    """Table 3's gains (each times the 6 x 6 identity)."""

    KP: float = 100.0
    KD: float = 20.0
    K: float = 10.0
    Lam: float = 2.0
    Gamma: float = 10.0

    def vector(self, controller: str) -> np.ndarray:
        """The 30 gains the compiled step takes: K_P, K_D, K, Lam, Gamma, each a 6-vector."""
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
        on = {"ctc": (1, 1, 0, 0, 0), "pcwo": (0, 0, 1, 1, 0), "pc": (0, 0, 1, 1, 1)}[controller]
        vals = (self.KP, self.KD, self.K, self.Lam, self.Gamma)
        return np.repeat([v * o for v, o in zip(vals, on)], 6).astype(float)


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
    def off() -> "Disturbances":
        return Disturbances(False, False, False)

    def draw(self, seed: int, n: int, Ts: float = TS):
        """Measurement noise on mu and dmu, and the effort disturbance, each (n, 6).

        One Generator, standard normals of shape (6, n) for mu noise, dmu noise, process
        noise and OU innovations, in that order, whatever is switched off.
        """
        rng = np.random.default_rng(seed)
        n_mu, n_dmu, n_proc, n_ou = (rng.standard_normal((6, n)) for _ in range(4))
        a = math.exp(-Ts / self.correlation_time)
        step = np.asarray(self.sigma_external)[:, None] * math.sqrt(1 - a * a) * n_ou
        ou = lfilter([0.0, 1.0], [1.0, -a], step, axis=1)  # x_{k+1} = a x_k + sigma sqrt(1-a^2) n_k, x_0 = 0
        z = np.zeros((6, n))
        mu = np.asarray(self.sigma_mu)[:, None] * n_mu if self.measurement else z
        dmu = np.asarray(self.sigma_dmu)[:, None] * n_dmu if self.measurement else z
        dist = (np.asarray(self.sigma_process)[:, None] * n_proc if self.process else z) + (
            ou if self.external else z)
        return mu.T, dmu.T, dist.T


def control_law(f, mu_m, dmu_m, ref, E, Z, p_hat, gains, Ts):
    """The one law behind CTC, PCWO and PC (see the module docstring), as CasADi expressions.

    f are the model's symbolic Functions; mu_m, dmu_m what the controller measures; ref the
    18 references; E, Z the integrals of e and xi. Returns tau_c, E_next, Z_next, eta_hat.
    """
    KP, KD, K, Lam, Gam = (gains[6 * i:6 * i + 6] for i in range(5))
    e, de = ref[:6] - mu_m, ref[6:12] - dmu_m
    xi = de + 2 * Lam * e + Lam**2 * E
    eta = Gam * Z
    a = ref[12:] + KP * e + KD * de + 2 * Lam * de + Lam**2 * e + K * xi + eta
    tau_c = ca.mtimes(f["mass_matrix"](mu_m, p_hat), a) + f["coriolis_dmu"](mu_m, dmu_m, p_hat) \
        + f["gravity"](mu_m, p_hat)
    return tau_c, E + Ts * e, Z + Ts * xi, eta


class ClosedLoop:
    """The compiled closed-loop step of one design, over chunks of ``chunk`` steps.

    Inputs of ``self.run`` (CasADi): x (12, plant state), E (6, integral of e),
    Z (6, integral of xi), then per step ref (18 = mu_r, dmu_r, ddmu_r), noise (12),
    dist (6), and constants p (true inertia), p_hat (controller's), fr, gains (30).
    Outputs: x, E, Z after every step, tau_c and eta_hat at every step.
    """

    def __init__(self, geom: Geometry, Ts: float = TS, chunk: int = 1000, compiled: bool = True):
        self.geometry, self.Ts, self.chunk = geom, Ts, chunk
        f = symbolic_functions(geom)
        fd = f["forward_dynamics"]
        x, E, Z = ca.MX.sym("x", 12), ca.MX.sym("E", 6), ca.MX.sym("Z", 6)
        ref, noise, dist = ca.MX.sym("ref", 18), ca.MX.sym("noise", 12), ca.MX.sym("dist", 6)
        p, ph, fr, k = ca.MX.sym("p", 11), ca.MX.sym("p_hat", 11), ca.MX.sym("fr", 5), ca.MX.sym("gains", 30)
        mu_m, dmu_m = x[:6] + noise[:6], x[6:] + noise[6:]
        tau_c, E_next, Z_next, eta = control_law(f, mu_m, dmu_m, ref, E, Z, ph, k, Ts)
        tau = tau_c + dist

        def rate(s):
            return ca.vertcat(s[6:], fd(s[:6], s[6:], tau, p, fr))

        k1 = rate(x)
        k2 = rate(x + Ts / 2 * k1)
        k3 = rate(x + Ts / 2 * k2)
        k4 = rate(x + Ts * k3)
        x_next = x + Ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        step = ca.Function("closed_loop_step", [x, E, Z, ref, noise, dist, p, ph, fr, k],
                           [x_next, E_next, Z_next, tau_c, eta])
        steps = step.mapaccum("closed_loop_steps", chunk, [0, 1, 2], [0, 1, 2])
        # The constants enter once a chunk, not once a step.
        REF, NOISE, DIST = ca.MX.sym("REF", 18, chunk), ca.MX.sym("NOISE", 12, chunk), ca.MX.sym("DIST", 6, chunk)
        outs = steps(x, E, Z, REF, NOISE, DIST, *(ca.repmat(c, 1, chunk) for c in (p, ph, fr, k)))
        run = ca.Function("closed_loop", [x, E, Z, REF, NOISE, DIST, p, ph, fr, k], outs,
                          ["x", "E", "Z", "ref", "noise", "dist", "p", "p_hat", "fr", "gains"],
                          ["x_next", "E_next", "Z_next", "tau_c", "eta_hat"])
        self.step = step
        if compiled:
            self.run = codegen.compile_library([run], f"rprs_closed_loop_{chunk}")[0]
        else:
            self.run = run


_LOOPS: dict = {}


def closed_loop(geom: Geometry, compiled: bool = True, Ts: float = TS) -> ClosedLoop:
    """The ClosedLoop of a design, built (and compiled) once per process."""
    key = (geom, compiled, Ts)
    if key not in _LOOPS:
        _LOOPS[key] = ClosedLoop(geom, Ts=Ts, compiled=compiled)
    return _LOOPS[key]


@dataclass
class GuardStop:
    """Where a run stopped because the mechanism stopped being physical."""

    time: float
    leg: int
    limit: str
    value: float

    def __str__(self):
        where = f"leg {self.leg}" if self.leg else "platform"  # leg 0: not one leg's limit
        return f"stopped at t = {self.time:.3f} s: {where}: {self.limit} ({self.value:.4g})"


def guard(mu: np.ndarray, geom: Geometry) -> tuple[int, int, str, float] | None:
    """First sample where the IK is undefined, a joint is on the axis, or a stroke end stop is hit."""
    sol = kin.ik(mu, geom)
    checks = (
        (~sol.defined | ~np.isfinite(sol.h), np.abs(sol.h), "IK undefined: |C_z - delta| >= l"),
        (sol.rho <= 1e-9, sol.rho, "spherical joint on the axis: rho = 0"),
        (sol.d < 0, sol.d, "stroke end stop: d < 0"),
        (sol.d > geom.d_max, sol.d, f"stroke end stop: d > d_max = {geom.d_max:g} m"),
    )
    first = None
    for bad, value, name in checks:
        hit = np.argwhere(bad)
        if len(hit):
            k, leg = hit[0]
            if first is None or k < first[0]:
                first = (int(k), int(leg) + 1, name, float(value[k, leg]))
    if not np.all(np.isfinite(mu)):
        k = int(np.argmax(~np.all(np.isfinite(mu), axis=1)))
        if first is None or k < first[0]:
            first = (k, 0, "numerical blow-up: non-finite state", float("nan"))
    return first


@dataclass
class SimulationResult:
    """One closed-loop run: time series and what they mean."""

    t: np.ndarray
    mu_r: np.ndarray
    mu: np.ndarray
    dmu: np.ndarray
    tau: np.ndarray
    eta: np.ndarray
    rho: np.ndarray
    s: np.ndarray
    controller: str
    path: str
    geometry: Geometry
    stop: GuardStop | None = None
    seconds: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        return self.stop is None

    @property
    def steps(self) -> int:
        return len(self.t)

    @property
    def position_error(self) -> np.ndarray:
        """|p_r - p| per sample, m."""
        return np.linalg.norm(self.mu_r[:, :3] - self.mu[:, :3], axis=1)

    @property
    def orientation_error(self) -> np.ndarray:
        """|o_r - o| per sample, rad."""
        return np.linalg.norm(self.mu_r[:, 3:] - self.mu[:, 3:], axis=1)

    @property
    def kappa_rms_mm(self) -> float:
        """Eq. 39 over every sample, transient included, mm."""
        return 1e3 * float(np.sqrt(np.mean(self.position_error**2)))

    @property
    def phi_rms_deg(self) -> float:
        """Eq. 40 over every sample, deg."""
        return math.degrees(float(np.sqrt(np.mean(self.orientation_error**2))))

    @property
    def singular_crossings(self) -> list[float]:
        """Times (s) at which s(mu) changes sign: the platform crossed the forward singularity."""
        sign = np.sign(self.s)
        k = np.flatnonzero(sign[1:] * sign[:-1] < 0) + 1
        return [float(self.t[i]) for i in k]

    @property
    def peak_rho(self) -> np.ndarray:
        """Largest |rho| per joint over the run: N m for the rotary joints, N for the prismatic."""
        return np.nanmax(np.abs(self.rho), axis=0)

    def design_margins(self, limits: ReachLimits = ReachLimits()) -> dict[str, float]:
        """Worst margin to each design limit of SPEC section 1 over the run (reported, not enforced)."""
        sol = kin.ik(self.mu, self.geometry)
        m = {"elevation_min": sol.phi - limits.phi_min, "elevation_max": limits.phi_max - sol.phi,
             "clearance": sol.rho - limits.rho_min, "stroke_min": sol.d, "stroke_max": self.geometry.d_max - sol.d,
             "singularity": np.where(np.isfinite(self.s), self.s, -np.inf) - limits.s_min}
        return {k: float(np.min(v)) for k, v in kin.worst_margin(m).items()}

    def summary(self) -> dict:
        return {
            "kappa_rms_mm": self.kappa_rms_mm, "phi_rms_deg": self.phi_rms_deg, "steps": self.steps,
            "seconds": self.seconds, "completed": self.completed,
            "stop": None if self.stop is None else str(self.stop),
            "singular_crossings": self.singular_crossings, "peak_rho": self.peak_rho.tolist(),
            "design_margins": self.design_margins(), "controller": self.controller, "path": self.path,
        }

    def to_pandas(self):
        import pandas as pd

        cols = {"t": self.t}
        names = ["x", "y", "z", "alpha", "beta", "gamma"]
        for j, n in enumerate(names):
            cols[f"{n}_ref"] = self.mu_r[:, j]
            cols[n] = self.mu[:, j]
        for j, n in enumerate(names):
            cols[f"tau_{n}"] = self.tau[:, j]
            cols[f"eta_{n}"] = self.eta[:, j]
        for j, n in enumerate(["th1", "th2", "th3", "d1", "d2", "d3"]):
            cols[f"rho_{n}"] = self.rho[:, j]
        cols["s"] = self.s
        return pd.DataFrame(cols)

    def to_csv(self, path) -> None:
        """Write the time series atomically (temporary file, then rename)."""
        import os
        import tempfile
        from pathlib import Path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.close(fd)
        try:
            self.to_pandas().to_csv(tmp, index=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def simulate(
    path,
    controller: str = "pc",
    geom: Geometry = DESIGNS["paper-W3"],
    *,
    duration: float | None = None,
    estimate_scale: float = 0.9,
    inertia: Inertia = TABLE2,
    payload: float = 0.0,
    friction: Friction = Friction(),
    disturbances: Disturbances = Disturbances(),
    seed: int = 0,
    gains: Gains = Gains(),
    constant_disturbance=None,
    compiled: bool = True,
    Ts: float = TS,
) -> SimulationResult:
    """Run one closed loop from rest at mu_r(0).

    Parameters
    ----------
    path : a callable t -> (mu_r, dmu_r, ddmu_r), e.g. control.paths.Circle()
    controller : "ctc", "pcwo" or "pc"
    duration : s; default the path's own
    estimate_scale : every mass and inertia the controller believes in, times this
    payload : kg at P, carried by the true plant only
    disturbances : which of SPEC's disturbances are on (Disturbances.off() is deterministic mode)
    seed : seeds the one Generator of every random draw
    constant_disturbance : (6,) effort added at every step, N and N m (for observer tests)
    Ts : control period, s (SPEC: 1 ms); another value compiles another loop
    """
    import time

    if payload < 0 or not math.isfinite(payload):
        raise ValueError(f"payload must be a non-negative mass in kg, got {payload}")
    gvec = gains.vector(controller)
    duration = path.duration if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive, got {duration}")
    inertia.warn_if_not_rigid()
    loop = closed_loop(geom, compiled, Ts)
    Ts, chunk = loop.Ts, loop.chunk
    n = int(round(duration / Ts))
    t = np.arange(n) * Ts
    mu_r, dmu_r, ddmu_r = path(t)
    ref = np.concatenate([mu_r, dmu_r, ddmu_r], axis=1)
    n_mu, n_dmu, dist = disturbances.draw(seed, n, Ts)
    if constant_disturbance is not None:
        dist = dist + np.asarray(constant_disturbance, dtype=float)
    noise = np.concatenate([n_mu, n_dmu], axis=1)
    p = replace(inertia, payload=payload).vector()
    p_hat = inertia.scaled(estimate_scale).vector()
    fr = friction.vector()
    x = np.r_[mu_r[0], np.zeros(6)]  # start at rest at mu_r(0)
    E, Z = np.zeros(6), np.zeros(6)
    X, TAU, ETA = np.empty((n, 12)), np.empty((n, 6)), np.empty((n, 6))
    # CasADi is column-major, so a C-ordered (steps, k) array is the k x steps input it wants:
    # the compiled chunk reads and writes these numpy buffers directly, with no conversion.
    n_pad = -(-n // chunk) * chunk

    def padded(a):
        return np.ascontiguousarray(np.pad(a, ((0, n_pad - n), (0, 0)), mode="edge"))

    ref, noise, dist = padded(ref), padded(noise), padded(dist)
    consts = [np.ascontiguousarray(v, dtype=float) for v in (p, p_hat, fr, gvec)]
    outs = [np.empty((chunk, 12)), np.empty((chunk, 6)), np.empty((chunk, 6)), np.empty((chunk, 6)),
            np.empty((chunk, 6))]
    buf, trigger = loop.run.buffer()
    for k, v in enumerate(consts):
        buf.set_arg(6 + k, memoryview(v))
    for k, v in enumerate(outs):
        buf.set_res(k, memoryview(v))
    stop, done = None, 0
    start = time.perf_counter()
    while done < n:
        m = min(chunk, n - done)
        sl = slice(done, done + m)
        state = [np.ascontiguousarray(v) for v in (x, E, Z)]
        for k, v in enumerate(state + [ref[done:done + chunk], noise[done:done + chunk], dist[done:done + chunk]]):
            buf.set_arg(k, memoryview(v))
        trigger()
        xs, Es, Zs, taus, etas = outs
        X[done] = x
        X[done + 1:done + m] = xs[:m - 1]
        TAU[sl], ETA[sl] = taus[:m], etas[:m]
        hit = guard(X[sl, :6], geom)
        if hit is not None:
            k, leg, limit, value = hit
            stop = GuardStop(float(t[done + k]), leg, limit, value)
            n_kept = done + k
            X, TAU, ETA, t, mu_r = X[:n_kept], TAU[:n_kept], ETA[:n_kept], t[:n_kept], mu_r[:n_kept]
            break
        x, E, Z = xs[m - 1].copy(), Es[m - 1].copy(), Zs[m - 1].copy()
        done += m
    seconds = time.perf_counter() - start
    mu, dmu = X[:, :6], X[:, 6:]
    with np.errstate(all="ignore"):
        # J once: for the joint efforts and, with J at home, for s = det J / det J(mu_home).
        J = kin.jacobian(mu, geom)
        rho = np.linalg.solve(np.swapaxes(J, -1, -2), TAU[..., None])[..., 0] if len(mu) else TAU
        s = np.linalg.det(J) / np.linalg.det(kin.jacobian(kin.home(mu[:, 2]), geom))
    return SimulationResult(t, mu_r, mu, dmu, TAU, ETA, rho, s, controller, getattr(path, "name", "path"),
                            geom, stop, seconds,
                            {"estimate_scale": estimate_scale, "payload": payload, "seed": seed,
                             "disturbances": disturbances, "gains": gains})
