"""The control laws of SPEC section 4: CTC, PCWO and PC as one law with different gains.

    a     = ddmu_r + K_P e + K_D de + 2 Lam de + Lam^2 e + K xi + Gamma Z
    tau_c = M^(mu) a + C^(mu, dmu) dmu + g^(mu),   xi = de + 2 Lam e + Lam^2 E,

CTC: K_P, K_D only; PCWO: K, Lam; PC: K, Lam, Gamma. So one compiled function serves
every controller, gain sweep, estimate, payload and design.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rprs.dynamics.params import TS, check_non_negative

CONTROLLERS = ("ctc", "pcwo", "pc")
N_STATE = 12  # the law's own state: E (integral of e) and Z (integral of xi)
N_GAINS = 30  # the gains the compiled law takes: K_P, K_D, K, Lam, Gamma, each a 6-vector


@dataclass(frozen=True)
class Gains:
    """Table 3's gains (each times the 6 x 6 identity)."""

    KP: float = 100.0
    KD: float = 20.0
    K: float = 10.0
    Lam: float = 2.0
    Gamma: float = 10.0

    def __post_init__(self):
        check_non_negative(self, ("KP", "KD", "K", "Lam", "Gamma"), "gain")

    def vector(self, controller: str) -> np.ndarray:
        """The 30 gains the compiled law takes: K_P, K_D, K, Lam, Gamma, each a 6-vector."""
        if controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
        on = {"ctc": (1, 1, 0, 0, 0), "pcwo": (0, 0, 1, 1, 0), "pc": (0, 0, 1, 1, 1)}[controller]
        vals = (self.KP, self.KD, self.K, self.Lam, self.Gamma)
        return np.repeat([v * o for v, o in zip(vals, on)], N_GAINS // 5).astype(float)


def control_law(f, mu_m, dmu_m, ref, E, Z, geo, p_hat, gains, Ts):
    """The one law behind CTC, PCWO and PC (see the module docstring), as CasADi expressions.

    f are a robot's model library's symbolic Functions (geometry as an input); mu_m, dmu_m what
    the controller measures; ref the 18 references [mu_r, dmu_r, ddmu_r]; E, Z the
    integrals of e and xi. Returns tau_c, E_next, Z_next, eta_hat.
    """
    import casadi as ca

    KP, KD, K, Lam, Gam = (gains[6 * i : 6 * i + 6] for i in range(5))
    e, de = ref[:6] - mu_m, ref[6:12] - dmu_m
    xi = de + 2 * Lam * e + Lam**2 * E
    eta = Gam * Z
    a = ref[12:] + KP * e + KD * de + 2 * Lam * de + Lam**2 * e + K * xi + eta
    tau_c = (
        ca.mtimes(f["mass_matrix"](mu_m, geo, p_hat), a)
        + f["coriolis_dmu"](mu_m, dmu_m, geo, p_hat)
        + f["gravity"](mu_m, geo, p_hat)
    )
    return tau_c, E + Ts * e, Z + Ts * xi, eta


__all__ = ["CONTROLLERS", "TS", "N_STATE", "N_GAINS", "Gains", "control_law"]
