import casadi as ca

from rprs.control import ControlLaw


def sliding_mode(t):
    """Sliding-mode control with a boundary layer: computed torque on s = de + Lam e, plus K tanh(s / phi)."""
    e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
    s = de + t.p["Lam"] * e
    a = t.ddmu_r + t.p["Lam"] * de + t.p["K"] * ca.tanh(s / t.p["phi"])
    return t.M @ a + t.C_dmu + t.g


SMC = ControlLaw("smc", sliding_mode, params={"Lam": [20.0] * 6, "K": [2.0] * 6, "phi": [0.05] * 6})
