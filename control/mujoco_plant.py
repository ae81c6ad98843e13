"""The same robot in MuJoCo, generated from the parameter dataclasses: an independent plant.

Each leg is a tree: a hinge about z carries the circular slider (body a), a slide
carries the linear slider (body b), and a hinge about the arm's tangential axis
carries the link. The platform is a free body; each spherical joint is an equality
``connect`` between a site at the link's end and a site on the platform. The tree is
laid out at the home pose with the joints' ``ref`` set there, so the model's default
configuration already closes the chain (the exported file opens assembled).

Geoms are for looks only (no contacts; every body's inertia is given explicitly).
``task_space_terms`` projects MuJoCo's mass matrix and gravity to task space through
the closed-chain map Phi (mu_dot -> the 15 joint rates), to compare with ours;
``MujocoPlant`` runs the same compiled control law with MuJoCo as the plant, a chunk of
control periods at a time in C (``mujoco_loop.c``, beside this file), or in Python.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from rprs.dynamics.kinematics import ik, joint_point_offsets
from rprs.dynamics.params import TABLE2, Geometry, Inertia
from rprs.dynamics.pose import casadi_ops, omega_body, rotation, rotation_sx
from rprs.dynamics.robots.rprs import ROBOT, SymbolicGeometry
from rprs.runtime import memo, warn_once

from .plants import Chunk, LawInputs

AXIAL = 1e-9  # kg m^2: a slender link's axial inertia, which MuJoCo needs positive
RHO_LIMIT = 1e5  # N m or N: a joint effort beyond this means the forward singularity is near
LOOPS = ("auto", "c", "python")  # how MujocoPlant runs its control periods


class ModelError(ValueError):
    """MuJoCo cannot load the model of a design; the message (one line) says why and names the body."""


def compile_mjcf(text: str):
    """``mujoco.MjModel`` of MJCF text, or ModelError with MuJoCo's reason on one line."""
    import mujoco

    try:
        return mujoco.MjModel.from_xml_string(text)
    except ValueError as e:  # mujoco's compiler: "Error: why\nElement name 'arm0', id 1, line 21"
        why = "; ".join(x.strip().removeprefix("Error: ") for x in str(e).splitlines() if x.strip())
        raise ModelError(f"MuJoCo cannot load the model of this design: {why}") from None


def _f(x) -> str:
    """A number for MJCF: the shortest text that reads back as the same double."""
    return repr(float(x))


def home_pose(geom: Geometry) -> np.ndarray:
    """The pose the model is laid out at: centred, level, the links at half their reach in height."""
    return np.array([0.0, 0.0, geom.delta + 0.5 * geom.l, 0.0, 0.0, 0.0])


def valid_platform_inertia(inertia: Inertia) -> tuple[float, float, float]:
    """Table 2's platform inertia where MuJoCo accepts it: each diagonal entry at most the sum of the others."""
    a, b, c = inertia.I_px, inertia.I_py, inertia.I_pz
    return min(a, b + c), min(b, a + c), min(c, a + b)


def mjcf(
    geom: Geometry,
    inertia: Inertia = TABLE2,
    timestep: float = 1e-3,
    axial: float = AXIAL,
    platform_inertia=(1.0, 1.0, 1.0),
    comment: str = "",
) -> str:
    """MJCF text for a design. The platform gets ``platform_inertia``; see load() for the true one.

    Bodies a and b only ever turn about the base z axis, so their x and y inertias never
    enter the dynamics: they are set to I/2 to satisfy MuJoCo's triangle check.
    """
    R, l = geom.slider_radius, geom.l
    i = inertia
    sol = ik(home_pose(geom), geom)
    legs = []
    for k, psi in enumerate(geom.psi):
        d0, phi0 = float(sol.d[k]), float(sol.phi[k])
        legs.append(f"""
    <body name="arm{k}" pos="0 0 0" euler="0 0 {_f(psi)}">
      <joint name="theta{k}" type="hinge" axis="0 0 1"/>
      <inertial pos="{_f(R)} 0 0" mass="{_f(i.m_a)}" diaginertia="{_f(i.I_a / 2)} {_f(i.I_a / 2)} {_f(i.I_a)}"/>
      <geom class="look" type="capsule" fromto="0 0 0 {_f(R)} 0 0" size="0.006" rgba="0.5 0.5 0.55 1"/>
      <geom class="look" type="box" pos="{_f(R)} 0 0" size="0.02 0.03 0.012" rgba="0.3 0.3 0.35 1"/>
      <body name="slider{k}" pos="{_f(d0)} 0 0">
        <joint name="d{k}" type="slide" axis="1 0 0" ref="{_f(d0)}"/>
        <inertial pos="0 0 0" mass="{_f(i.m_b)}" diaginertia="{_f(i.I_b / 2)} {_f(i.I_b / 2)} {_f(i.I_b)}"/>
        <geom class="look" type="box" size="0.025 0.018 0.012" rgba="0.85 0.45 0.1 1"/>
        <body name="link{k}" pos="0 0 {_f(geom.delta)}" euler="0 {_f(phi0)} 0">
          <joint name="phi{k}" type="hinge" axis="0 1 0" ref="{_f(phi0)}"/>
          <inertial pos="{_f(-l / 2)} 0 0" mass="{_f(i.m_l)}" diaginertia="{_f(axial)} {_f(i.I_l)} {_f(i.I_l)}"/>
          <site name="tip{k}" pos="{_f(-l)} 0 0"/>
          <geom class="look" type="capsule" fromto="0 0 0 {_f(-l)} 0 0" size="0.007" rgba="0.2 0.45 0.8 1"/>
        </body>
      </body>
    </body>""")
    sites = "".join(
        f'\n      <site name="joint{k}" pos="{_f(c[0])} {_f(c[1])} {_f(c[2])}"/>'
        for k, c in enumerate(geom.attachments)
    )
    connects = "".join(
        f'\n    <connect site1="tip{k}" site2="joint{k}" solref="0.002 1" solimp="0.9999 0.9999 0.001"/>'
        for k in range(3)
    )
    motors = "".join(f'\n    <motor joint="{j}{k}"/>' for j in ("theta", "d") for k in range(3))
    m_p = i.m_p + i.payload
    Ip = " ".join(_f(v) for v in platform_inertia)
    z0 = home_pose(geom)[2]
    return f"""<mujoco model="3-RPRS">{comment}
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(timestep)}" integrator="RK4" gravity="0 0 -9.81"/>
  <default>
    <default class="look"><geom contype="0" conaffinity="0" group="1"/></default>
  </default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1" diffuse="0.9 0.9 0.9"/>
    <camera name="view" pos="0.9 -0.9 0.42" xyaxes="0.707 0.707 0 -0.148 0.148 0.978"/>
    <geom class="look" type="cylinder" pos="0 0 -0.015" size="{_f(R * 1.05)} 0.005" rgba="0.75 0.75 0.78 1"/>
    <geom class="look" type="cylinder" pos="0 0 0" size="0.02 0.02" rgba="0.3 0.3 0.3 1"/>{"".join(legs)}
    <body name="platform" pos="0 0 {_f(z0)}">
      <freejoint name="platform"/>
      <inertial pos="0 0 0" mass="{_f(m_p)}" diaginertia="{Ip}"/>{sites}
      <geom class="look" type="cylinder" size="{_f(geom.r * 1.15)} 0.005" rgba="0.8 0.8 0.2 1"/>
    </body>
  </worldbody>
  <equality>{connects}
  </equality>
  <actuator>{motors}
  </actuator>
</mujoco>
"""


def export_mjcf(geom: Geometry, inertia: Inertia = TABLE2, timestep: float = 1e-3) -> str:
    """The model as a file for MuJoCo's own tools (``python -m mujoco.viewer --mjcf robot.xml``).

    MuJoCo's compiler rejects an inertia that breaks the rigid-body triangle inequality,
    as Table 2's platform diag(0.2, 0.02, 0.03) does; the file then carries the nearest
    one it accepts, and a comment says so.
    """
    from rprs import __version__

    valid = valid_platform_inertia(inertia)
    exact = (inertia.I_px, inertia.I_py, inertia.I_pz)
    g = geom
    lines = [
        f"generated by rprs {__version__}: design r = {_f(g.r)} m, l = {_f(g.l)} m, d_max = {_f(g.d_max)} m, "
        f"delta = {_f(g.delta)} m, R = {_f(g.slider_radius)} m.",
        (
            "Every body carries Table 2's mass and inertia"
            if inertia == TABLE2
            else "Every body carries the design's own mass and inertia"
        )
        + ", with these changes:",
        f"- the links' axial inertia is {AXIAL:g} kg m^2 (a slender rod has none; MuJoCo needs it positive);",
        "- bodies a and b turn only about z, so their unused x and y inertias are I/2 (MuJoCo's check);",
    ]
    if valid != exact:
        lines.append(
            f"- the platform's diag{exact} breaks the rigid-body triangle inequality, which MuJoCo's "
            f"compiler rejects; this file uses diag{valid}, the nearest diagonal it accepts. The "
            "toolkit's own co-simulation writes the exact values into the compiled model instead "
            "(rprs.control.mujoco_plant.load)."
        )
    lines.append("The tree is laid out at the home pose with each joint's ref there, so the chain opens closed.")
    comment = "\n  <!--\n" + "\n".join(f"    {line}" for line in lines) + "\n  -->"
    return mjcf(geom, inertia, timestep, platform_inertia=valid, comment=comment)


def load(geom: Geometry, inertia: Inertia = TABLE2, timestep: float = 1e-3, axial: float = AXIAL):
    """Compile the model and write the true platform inertia after MuJoCo's own checks.

    Table 2's diag(0.2, 0.02, 0.03) breaks the rigid-body triangle inequality, so the
    compiler rejects it; the dynamics do not care, so it is written into the compiled model.
    """
    import mujoco

    model = compile_mjcf(mjcf(geom, inertia, timestep, axial))
    exact = (inertia.I_px, inertia.I_py, inertia.I_pz)
    if min(exact) < mujoco.mjMINVAL:  # written past the compiler, so held to its bound here
        raise ModelError(
            f"MuJoCo cannot load the model of this design: the platform's inertia diag{exact} kg m^2 has an "
            f"entry below MuJoCo's smallest, mjMINVAL = {mujoco.mjMINVAL:g}"
        )
    b = model.body("platform").id
    model.body_inertia[b] = [inertia.I_px, inertia.I_py, inertia.I_pz]
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)  # MuJoCo 4 caches quantities derived from the inertias
    if not inertia.is_rigid_body_platform:
        warn_once(
            "mujoco platform inertia", "MuJoCo model: platform inertia written after compilation; no rigid body has it"
        )
    return model, data


def joint_order(model) -> list[int]:
    """qpos addresses of theta0-2, d0-2, phi0-2, then the free joint's 7."""
    names = [f"{j}{k}" for j in ("theta", "d", "phi") for k in range(3)]
    return [model.joint(n).qposadr[0] for n in names] + [model.joint("platform").qposadr[0]]


def set_pose(model, data, geom: Geometry, mu, dmu=None) -> None:
    """Assemble the closed chain at pose mu (and rates dmu) from our IK and Phi."""
    import mujoco

    mu = np.asarray(mu, dtype=float)
    sol = ik(mu, geom)
    adr = joint_order(model)
    for k in range(3):
        data.qpos[adr[k]] = sol.theta[k] - geom.psi[k]
        data.qpos[adr[3 + k]] = sol.d[k]
        data.qpos[adr[6 + k]] = sol.phi[k]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rotation(mu[3:]).ravel())
    data.qpos[adr[9] : adr[9] + 3] = mu[:3]
    data.qpos[adr[9] + 3 : adr[9] + 7] = quat
    data.qvel[:] = 0 if dmu is None else phi_map(geom)(mu) @ np.asarray(dmu, dtype=float)
    mujoco.mj_forward(model, data)


@memo
def phi_map(geom: Geometry):
    """Phi(mu): mu_dot -> the 15 joint rates [theta_dot, d_dot, phi_dot, v_world, w_body]."""
    import casadi as ca

    mu, dmu = ca.SX.sym("mu", 6), ca.SX.sym("dmu", 6)
    parts = ca.vertsplit(mu)
    q = ROBOT.ik_sx(mu, SymbolicGeometry(ca.DM(geom.vector()), geom.psi))
    offsets = joint_point_offsets(parts[3], parts[4], parts[5], geom.r, geom.psi, casadi_ops())
    phis = ca.vertcat(*[ca.asin((mu[2] + off[2] - geom.delta) / geom.l) for off in offsets])
    w_body = omega_body(rotation_sx(mu[3], mu[4], mu[5]), mu, dmu)
    rates = ca.vertcat(ca.jacobian(q, mu) @ dmu, ca.jacobian(phis, mu) @ dmu, dmu[:3], w_body)
    f = ca.Function("phi", [mu], [ca.jacobian(rates, dmu)])
    return lambda m: np.array(f(m))


def task_space_terms(model, data, geom: Geometry, mu):
    """MuJoCo's mass matrix and gravity projected to task space: Phi^T M_q Phi and Phi^T g_q."""
    import mujoco

    set_pose(model, data, geom, mu)
    # Columns of Phi are in our joint order; MuJoCo's dofs follow its own.
    dof = [model.jnt_dofadr[model.joint(f"{j}{k}").id] for j in ("theta", "d", "phi") for k in range(3)]
    free = model.jnt_dofadr[model.joint("platform").id]
    order = dof + list(range(free, free + 6))
    Mq = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, Mq)  # MuJoCo 4: (m, d, dst)
    Phi = phi_map(geom)(mu)
    Mq, gq = Mq[np.ix_(order, order)], data.qfrc_bias[order]  # qfrc_bias at rest is gravity alone
    return Phi.T @ Mq @ Phi, Phi.T @ gq


# ----------------------------------------------------------------------------- co-simulation


@memo
def mujoco_controller(Ts: float = 1e-3, psi=None, compiled: bool = True):
    """The compiled law for the joint-space plant, one call a control period (every design).

    Inputs: meas (13 = P, quaternion w x y z, linear velocity in the world frame, angular
    velocity in the body frame), noise (12), ref (18), E, Z, geo (5), p_hat, gains, dist (6).
    It converts the platform's state to mu and Euler rates, adds the measurement noise,
    applies the same law as the task-space plant, and returns rho = J^-T (tau_c + tau_d)
    at the measured pose, with tau_c, E, Z, eta_hat, the noise-free mu, dmu, and s(mu).
    """
    import casadi as ca

    from rprs.dynamics import codegen
    from rprs.dynamics.equations import DEFAULT_FORMULATION, N_GEO, N_P, library
    from rprs.dynamics.params import PSI

    from .laws import control_law

    f = library(DEFAULT_FORMULATION, PSI if psi is None else psi, compiled=False).symbolic
    meas, noise, ref = ca.SX.sym("meas", 13), ca.SX.sym("noise", 12), ca.SX.sym("ref", 18)
    E, Z, geo, ph, k, dist = (
        ca.SX.sym(n, m) for n, m in (("E", 6), ("Z", 6), ("geo", N_GEO), ("p_hat", N_P), ("gains", 30), ("dist", 6))
    )
    w, x, y, z = (meas[3 + i] for i in range(4))
    R = ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )
    angles = ca.vertcat(ca.atan2(R[1, 0], R[0, 0]), -ca.asin(R[2, 0]), ca.atan2(R[2, 1], R[2, 2]))
    # Euler rates from the body angular velocity: w_b = Em(angles) a_dot (eq. 2's chain rule).
    a, ad = ca.SX.sym("a", 3), ca.SX.sym("ad", 3)
    w_b = omega_body(rotation_sx(a[0], a[1], a[2]), a, ad)
    Em = ca.Function("Em", [a], [ca.jacobian(w_b, ad)])(angles)
    mu = ca.vertcat(meas[:3], angles)
    dmu = ca.vertcat(meas[7:10], ca.solve(Em, meas[10:13]))
    mu_m, dmu_m = mu + noise[:6], dmu + noise[6:]
    tau_c, E_next, Z_next, eta = control_law(f, mu_m, dmu_m, ref, E, Z, geo, ph, k, Ts)
    rho = f["joint_efforts"](mu_m, tau_c + dist, geo)
    s = f["singularity"](mu, geo)
    fn = ca.Function(
        "mujoco_controller", [meas, noise, ref, E, Z, geo, ph, k, dist], [rho, tau_c, E_next, Z_next, eta, mu, dmu, s]
    )
    return codegen.compile_library([fn], "rprs_mujoco_controller")[0] if compiled else fn


def _mujoco_c_flags():
    """Compiler arguments for C that calls MuJoCo, or why there are none.

    The headers and the library come from the installed mujoco wheel, the library the
    Python bindings load, so that the loop and the bindings share one libmujoco (and
    one layout of mjModel and mjData). The rpath lets the library find it at load time.
    """
    import mujoco

    root = Path(mujoco.__file__).resolve().parent
    header = root / "include" / "mujoco" / "mujoco.h"
    # The wheel has no unversioned libmujoco.so for -lmujoco: link the file itself (its soname is recorded).
    libs = sorted(root.glob("libmujoco.so*")) + sorted(root.glob("libmujoco*.dylib"))
    if not header.is_file() or not libs:
        return f"the mujoco package in {root} ships no {'C headers' if not header.is_file() else 'libmujoco'}"
    flags = [f"-I{root / 'include'}", str(libs[0]), f"-Wl,-rpath,{root}"]
    if sys.platform.startswith("linux"):
        # A missing MuJoCo symbol fails the build, not the first call; and the loop calls its own
        # mujoco_controller, not the one of rprs_mujoco_controller (same name) should that be global.
        flags += ["-Wl,--no-undefined", "-Wl,-Bsymbolic"]
    return flags


@memo
def mujoco_loop(Ts: float = 1e-3, psi=None):
    """The co-simulation loop in C (``mujoco_loop.c``) with the controller's generated C, built once.

    Returns the ctypes function ``rprs_mujoco_loop`` (see the C file for its arguments),
    or a one-line reason why it is not available: no compiler, RPRS_NO_COMPILE, a failed
    build or load (through ``codegen.shared_library``, cached with its SHA-256), or a
    MuJoCo whose version differs from the headers the library was built with.
    """
    import ctypes
    from importlib import resources

    import mujoco

    from rprs.dynamics import codegen

    flags = _mujoco_c_flags()
    if isinstance(flags, str):
        return flags
    try:
        source = resources.files("rprs.control").joinpath("mujoco_loop.c").read_bytes()
    except OSError as e:
        return f"mujoco_loop.c is missing from the installed rprs.control ({e.strerror or e})"
    built = codegen.shared_library(
        [mujoco_controller(Ts, psi, compiled=False)], "rprs_mujoco_loop", [("mujoco_loop.c", source)], flags
    )
    if isinstance(built, str):
        return built
    try:
        lib = ctypes.CDLL(str(built[1]))  # already loaded by the check in shared_library: the same handle
    except OSError as e:
        return f"{built[1].name} does not load through ctypes ({e})"
    if lib.rprs_mujoco_loop_version() != mujoco.mj_version():
        return (
            f"{built[1].name} was built for MuJoCo {lib.rprs_mujoco_loop_version()}, but "
            f"{mujoco.mj_version()} is loaded"
        )
    fn = lib.rprs_mujoco_loop
    fn.restype = ctypes.c_int
    fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, *[ctypes.c_void_p] * 16]
    return fn


class MujocoPlant:
    """The robot as a closed chain in MuJoCo, driven through its six actuated joints.

    MuJoCo steps once (RK4, Ts) between control updates, with the joint efforts
    rho = J^-T (tau_c + tau_d) held; friction acts at the actuated joints as efforts. A
    joint-actuated plant cannot pass the forward singularity: ``advance`` stops at the
    first step where s(mu) has changed sign since the start, or an effort passes
    ``rho_limit`` or is not finite, and reports how many steps it ran.

    Parameters
    ----------
    geom, inertia, friction : the true plant
    law : the controller's inputs (design vector, estimated inertias, gains, Ts in s)
    rho_limit : joint effort at which the plant stops, N m or N
    loop : how a chunk of control periods runs. "c": one call into compiled C (the loop of
        ``mujoco_loop.c`` around ``mj_step`` and the generated controller), RuntimeError when
        it cannot be built; "python": a Python loop around ``mj_step`` and the compiled
        controller (the reference the C loop is tested against); "auto" (default): "c", else
        "python" with a one-line message on stderr. Both give the same numbers. ``self.loop``
        says which one runs.
    """

    name = "mujoco"
    joint_actuated = True

    def __init__(self, geom, inertia, friction, law: LawInputs, rho_limit: float = RHO_LIMIT, loop: str = "auto"):
        if loop not in LOOPS:
            raise ValueError(f"loop must be one of {', '.join(LOOPS)}, got {loop!r}")
        self.geom, self.friction, self.rho_limit = geom, friction, rho_limit
        self.model, self.data = load(geom, inertia, law.Ts)
        self.chunk = 1000
        m = self.model
        self._act = [m.jnt_dofadr[m.joint(f"{j}{k}").id] for j in ("theta", "d") for k in range(3)]
        self._body = m.body("platform").id
        self._free = m.jnt_dofadr[m.joint("platform").id]
        self._b = np.r_[[friction.b_rot] * 3, [friction.b_pris] * 3]
        self._fc = np.r_[[friction.fc_rot] * 3, [friction.fc_pris] * 3]
        consts = [np.ascontiguousarray(v, dtype=float) for v in (law.geo, law.p_hat, law.gains)]
        self._s0: float | None = None
        self.max_violation = 0.0
        c = None if loop == "python" else mujoco_loop(law.Ts, geom.psi)
        if isinstance(c, str):
            if loop == "c":
                raise RuntimeError(f"the C co-simulation loop is not available: {c}")
            from rprs.dynamics import codegen

            codegen.notice(("mujoco loop", c), f"{c}; the MuJoCo co-simulation runs its Python loop (slower)")
            c = None
        self.loop = "python" if c is None else "c"
        if c is not None:
            self._c, self._consts = c, consts
            self._idx = np.array([self._body, self._free, *self._act], dtype=np.intc)
            self._fric = np.r_[self._b, self._fc, friction.v_s, rho_limit].astype(float)
            self._state = np.zeros(15)  # E, Z, s0, s0 set, max |efc_pos|: see mujoco_loop.c
            return
        ctl = mujoco_controller(law.Ts, geom.psi)
        # Bound once: each step copies into these buffers in place and triggers the compiled call.
        self._ins = [np.zeros(13), np.zeros(12), np.zeros(18), np.zeros(6), np.zeros(6), *consts, np.zeros(6)]
        self._outs = [np.zeros(6) for _ in range(7)] + [np.zeros(1)]
        self._buf, self._trigger = ctl.buffer()
        for i, v in enumerate(self._ins):
            self._buf.set_arg(i, v.data)
        for i, v in enumerate(self._outs):
            self._buf.set_res(i, v.data)

    def start(self, mu0) -> None:
        """At rest at mu0, the law's integrals at zero (the constraint-violation maximum runs on)."""
        set_pose(self.model, self.data, self.geom, mu0)  # at rest at mu0
        if self.loop == "c":
            self._state[:14] = 0.0
        else:
            self._ins[3][:] = 0.0
            self._ins[4][:] = 0.0
        self._s0 = None

    def advance(self, ref: np.ndarray, noise: np.ndarray, dist: np.ndarray) -> Chunk:
        """Run m <= chunk control periods; inputs (m, 18), (m, 12), (m, 6); stops early by the rule above."""
        if self.loop == "c":
            return self._advance_c(ref, noise, dist)
        import mujoco

        model, data = self.model, self.data
        meas, nz, rf, Ein, Zin = self._ins[:5]
        ds = self._ins[-1]
        rho, tau_c, E_next, Z_next, eta, mu, dmu, s_k = self._outs
        m = len(ref)
        MU, DMU, TAU, ETA, RHO = (np.empty((m, 6)) for _ in range(5))
        S = np.empty(m)
        body, free, act = self._body, self._free, self._act
        stopped = None
        for k in range(m):
            meas[:3], meas[3:7] = data.xpos[body], data.xquat[body]
            meas[7:10], meas[10:13] = data.qvel[free : free + 3], data.qvel[free + 3 : free + 6]
            nz[:], rf[:], ds[:] = noise[k], ref[k], dist[k]
            self._trigger()
            MU[k], DMU[k], TAU[k], ETA[k], RHO[k], S[k] = mu, dmu, tau_c, eta, rho, s_k[0]
            Ein[:], Zin[:] = E_next, Z_next
            if data.nefc:
                self.max_violation = max(self.max_violation, float(np.abs(data.efc_pos[: data.nefc]).max()))
            if self._s0 is None:
                self._s0 = S[k]
            if S[k] * self._s0 < 0 or not np.all(np.abs(rho) <= self.rho_limit):
                stopped = k + 1  # this sample shows why; the harness's guard names it
                break
            qd = data.qvel[act]
            data.ctrl[:] = rho
            data.qfrc_applied[act] = -(self._b * qd + self._fc * np.tanh(qd / self.friction.v_s))
            mujoco.mj_step(model, data)
        return self._chunk((MU, DMU, TAU, ETA, RHO, S), m if stopped is None else stopped, stopped)

    def _advance_c(self, ref, noise, dist) -> Chunk:
        """The same chunk as the Python loop, in one call into mujoco_loop.c."""
        import ctypes

        m = len(ref)
        ins = [np.ascontiguousarray(a, dtype=float) for a in (ref, noise, dist)]
        if [a.shape for a in ins] != [(m, 18), (m, 12), (m, 6)]:  # the C reads these many rows and columns
            raise ValueError(f"advance takes ref (m, 18), noise (m, 12), dist (m, 6); got {[a.shape for a in ins]}")
        MU, DMU, TAU, ETA, RHO = (np.empty((m, 6)) for _ in range(5))
        S = np.empty(m)
        stop = ctypes.c_int(0)
        arrays = [*ins, *self._consts, self._idx, self._fric, self._state, MU, DMU, TAU, ETA, RHO, S]
        n = self._c(
            self.model._address, self.data._address, m, *(a.ctypes.data for a in arrays), ctypes.addressof(stop)
        )
        if n < 0:
            raise MemoryError("the C co-simulation loop could not allocate the controller's work memory")
        self.max_violation = float(self._state[14])
        self._s0 = float(self._state[12]) if self._state[13] else None
        return self._chunk((MU, DMU, TAU, ETA, RHO, S), n, n if stop.value else None)

    def _chunk(self, rows, n: int, stopped: int | None) -> Chunk:
        """The first n rows of the chunk's records, with the constraint-violation maximum so far."""
        mu, dmu, tau, eta, rho, s = (a[:n] for a in rows)
        return Chunk(mu, dmu, tau, eta, rho, s, stopped, {"max_constraint_violation_m": self.max_violation})


__all__ = [
    "mjcf",
    "export_mjcf",
    "load",
    "set_pose",
    "task_space_terms",
    "phi_map",
    "MujocoPlant",
    "mujoco_controller",
    "mujoco_loop",
    "home_pose",
    "RHO_LIMIT",
    "LOOPS",
]
