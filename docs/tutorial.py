# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Tutorial: from a pose to a closed loop on MuJoCo
#
# This notebook is for an engineer who is new to the 3-RPRS. It walks through the
# toolkit's public API in the order you would use it on a new robot:
#
# 1. the inverse kinematics of one pose, and its margins to the reach limits;
# 2. the forward-singularity measure *s* over a workspace;
# 3. sizing a robot (r, l, d_max) for a box workspace, and for a path;
# 4. the joint efforts of that robot along the path;
# 5. a closed-loop run of the PC controller on it, plotted;
# 6. the same run on MuJoCo, an independent multibody plant, and the difference;
# 7. a control law of your own, on both plants and exported to C.
#
# Its time, from an empty compile cache and from a warm one, is in [the timings](timings.md),
# on the machine of that table (`python docs/make_tutorial.py` executes it and prints the
# time); on the very first run, part of it is compiling the C libraries it caches. The test suite
# executes it (`tests/test_docs.py`) and checks the numbers it prints, so what you read
# here is what the code does today. Get it as a notebook, [tutorial.ipynb](tutorial.ipynb),
# or as its jupytext source, [tutorial.py](tutorial.py).
#
# **The robot.** A platform (radius *r*) is held by three legs. Leg *i* has an actuated
# rotary joint θ_i about the base's vertical axis, which carries a radial guide-way; along
# it an actuated prismatic joint places a slider at distance d_i from the axis; from the
# slider a link of length *l* rises, through a passive revolute joint, to a spherical
# joint on the platform. The six actuated joints are q = [θ1, θ2, θ3, d1, d2, d3], in
# that order everywhere; d_i runs from 0 to the stroke d_max. The pose is
# μ = [Px, Py, Pz, α, β, γ] with R = Rz(α)·Ry(β)·Rx(γ) (eq. 2). Everything is SI
# (m, rad, N, N·m); degrees appear only when we print. See [Conventions](conventions.md).

# %% [markdown]
# The verbs a script needs are in the flat namespace, for any robot: `rprs.ik`, `rprs.fk`,
# `rprs.reach`, `rprs.effort`, `rprs.optimize`, `rprs.simulate`, `rprs.export_controller`,
# `rprs.load_design`, ... Everything else is in the subpackages `rprs.dynamics`, `rprs.design`
# and `rprs.control`.

# %%
import math
import tempfile

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

import rprs
from rprs.control import ControlLaw, Disturbances, Polygon, load_law
from rprs.design import PathTask, check_box
from rprs.dynamics import (
    DESIGNS,
    TABLE2,
    WORKSPACES,
    GeometryBatch,
    ReachError,
    ReachLimits,
    margins,
    require_reachable,
    singularity_measure,
)
from rprs.dynamics.effort import TaskSamples, efforts

np.set_printoptions(precision=6, suppress=True)
plt.rcParams.update({"figure.dpi": 80, "figure.figsize": (9, 4)})

# %% [markdown]
# The paper's Table 2 gives the platform an inertia diag(0.2, 0.02, 0.03) kg·m², which
# no rigid body can have (0.2 > 0.02 + 0.03). The toolkit keeps the paper's values,
# `rprs model` says so (and the [model page](model.md) explains what each plant does with
# them); an inertia of your own that no rigid body has is warned about once.

# %%
print("Table 2's platform is a real rigid body:", TABLE2.is_rigid_body_platform)

# %% [markdown]
# ## 1. One pose: joints and margins
#
# `DESIGNS` holds the paper's three designs of Table 1 and `vp`. `paper-W3` is the
# one the paper controls: r = 0.064 m, l = 0.514 m, d_max = 0.884 m. `ik` takes any array
# of poses of shape (..., 6) and is vectorised; here, one pose 5 cm beside the axis,
# 20 cm up, level.

# %%
w3 = DESIGNS["paper-W3"]
mu = np.array([0.05, 0.0, 0.2, 0.0, 0.0, 0.0])  # m, rad
sol = rprs.ik(mu, w3)
print("q =", np.array2string(sol.q, precision=9))
print("theta (deg):", np.degrees(sol.theta))
print("link elevation phi (deg):", np.degrees(sol.phi))
print("distance of each spherical joint to the axis rho (m):", sol.rho)

# %% [markdown]
# Every pose must meet four reach limits on every leg (SPEC section 1): link elevation
# 5°–75°, axis clearance ρ_i ≥ 5 mm, stroke 0 ≤ d_i ≤ d_max, and the forward-singularity
# margin s ≥ 0.05, where s(μ) = det J(μ) / det J(μ_home) is 1 at home (the platform
# level on the axis, at the same height) and 0 on the singularity. `rprs.reach` reports
# the margins and never raises; `require_reachable` raises a `ReachError` that names the
# leg, the limit, the value and its bound.

# %%
report = rprs.reach(mu, w3)
print("reachable:", report.reachable, f"  s = {report.s:.4f}")
for name, value in report.margins.items():  # per leg, or one value for the platform
    print(f"  margin {name:14s}", np.atleast_1d(value))

# %%
home = np.array([0.0, 0.0, 0.15, 0.0, 0.0, 0.0])
on_the_circle = np.array([w3.r, 0.0, 0.15, 0.0, 0.0, 0.0])  # |P_xy| = r, level
s_home = singularity_measure(home, w3)
s_circle = singularity_measure(on_the_circle, w3)
on_circle = "below 1e-12" if abs(s_circle) < 1e-12 else f"{abs(s_circle):.0e}"
print(f"s at home = {s_home:.3f}; s at |P_xy| = r: {on_circle} (zero to rounding)")
try:
    require_reachable(on_the_circle, w3)
except ReachError as e:
    print("ReachError:", str(e).split(", s =")[0])  # s there is zero to rounding: its digits are noise

# %% [markdown]
# ## 2. Sizing a robot for a box workspace
#
# At zero tilt, s = 0 exactly where |P_xy| = r: the base axis pierces the circle of the
# spherical joints, and the three force lines of the legs meet in one point. A box of
# half-width a therefore needs r > a√2. The paper's designs do not know this, so they
# fail the limits on the paper's own workspace W1 (x, y in ±0.1 m, z in 0.05–0.25 m).
# `check_box` certifies a design over a whole box: exactly for elevation, clearance and
# stroke, and by a dense scan refined by local minimisation for s.

# %%
box = WORKSPACES["W1"]
for name in ("paper-W1", "paper-W3"):
    print(f"{name} on W1: broken limits", check_box(DESIGNS[name], box).broken)

# %% [markdown]
# `optimize` minimises the size r + l + d_max (eq. 32's bounds: r < 0.4, l < 0.8,
# d_max < 1 m) with a DEAP genetic algorithm over a growing set of poses, polishes the
# best design with SLSQP, and certifies the answer over the whole box. The run is seeded
# (`seed=1` by default), so it gives the same design every time.

# %%
w1 = rprs.optimize(box)
g1 = w1.geometry
assert g1 is not None and w1.report is not None  # None only when no design is feasible
print(f"W1 design: r = {g1.r:.5f} m, l = {g1.l:.5f} m, d_max = {g1.d_max:.5f} m")
print(f"W1 size r + l + d_max = {g1.size:.5f} m")
print(f"W1 design certified: {w1.certified} ({w1.message})")
print(f"r / (0.1 * sqrt 2) = {g1.r / (0.1 * math.sqrt(2)):.3f}")
for limit, worst in w1.report.worst.items():
    print(f"  worst {limit:12s} margin {worst.margin:9.3g} at P = {worst.pose[:3]} m")

# %% [markdown]
# The smallest robot sits on its limits: the elevation, stroke and singularity margins
# are zero to 1e-10, the elevation at the box's top centre, the stroke at a bottom corner
# and the singularity on a vertical edge of the box, and r is 8 % above the
# bound a√2 that the singular circle sets. (Units of a margin: rad for elevation, m for
# clearance and stroke, none for s.)

# %% [markdown]
# ## 3. The singularity measure over the workspace
#
# `margins` is vectorised too, and never raises: where the IK is undefined it gives −∞
# for s. Here s is mapped over an xy grid at the mid height of W1 (z = 0.15 m), for
# `paper-W3` and for the certified W1 design. The black line is s = 0, the forward
# singularity (the circle |P_xy| = r at zero tilt); the dashed line is the limit
# s = 0.05; the green square is W1.

# %%
x = np.linspace(-0.2, 0.2, 161)
X, Y = np.meshgrid(x, x)
grid = np.zeros(X.shape + (6,))
grid[..., 0], grid[..., 1], grid[..., 2] = X, Y, 0.15

inside = (np.abs(X) <= box.xmax) & (np.abs(Y) <= box.ymax)
width, depth = box.xmax - box.xmin, box.ymax - box.ymin
levels = np.linspace(-1.0, 1.5, 26)

fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), sharey=True)
for ax, (label, design) in zip(axes, [("paper-W3", w3), ("certified W1 design", g1)]):
    s = margins(grid, design)["singularity"] + ReachLimits().s_min
    cs = ax.contourf(X, Y, np.clip(s, -1.0, 1.5), levels=levels, cmap="RdBu")
    ax.contour(X, Y, s, levels=[0.0], colors="k", linewidths=1.5)
    ax.contour(X, Y, s, levels=[0.05], colors="k", linestyles="--", linewidths=1.0)
    ax.add_patch(plt.Rectangle((box.xmin, box.ymin), width, depth, fill=False, ec="limegreen", lw=2))
    ax.set_title(f"{label} (r = {design.r:.3f} m)\nleast s over W1 at z = 0.15 m: {s[inside].min():.2f}")
    ax.set_xlabel("Px (m)")
    ax.set_aspect("equal")
axes[0].set_ylabel("Py (m)")
fig.colorbar(cs, ax=axes, label="s (clipped to [-1, 1.5])")
plt.show()

# %% [markdown]
# ## 4. Sizing a robot for a path
#
# A robot that only has to follow one path can be much smaller than one that covers a
# box. `PathTask` certifies a design along a path continuously: samples every 10 ms,
# every local minimum of every margin refined between its samples, and every sign change
# of s (a crossing of the forward singularity) found. On `paper-W3` the paper's polygon
# (eqs. 34–37) crosses the singularity eight times:

# %%
polygon = Polygon()
on_w3 = PathTask(polygon).certify(w3)
print("paper-W3 on the polygon: feasible", on_w3.feasible, "; broken", on_w3.broken)
print("  crossings at t (s):", np.round(on_w3.crossings, 3))

# %% [markdown]
# We size for the polygon with 10 mm of stroke kept free at each end for the
# controller's tracking error (`stroke_reserve`; the command line's
# `rprs optimize --path polygon` does the same by default):

# %%
limits = ReachLimits(stroke_reserve=0.01)
sized = rprs.optimize(PathTask(polygon), limits=limits)
geom = sized.geometry
assert geom is not None and sized.report is not None  # None only when no design is feasible
s_least = sized.report.worst["singularity"].margin + limits.s_min
print(f"polygon design: r = {geom.r:.5f} m, l = {geom.l:.5f} m, d_max = {geom.d_max:.5f} m")
print(f"polygon size r + l + d_max = {geom.size:.5f} m")
print(f"polygon design certified: {sized.certified}; crossings {sized.report.crossings}")
print(f"smallest s along the polygon: {s_least:.4f}")

# %% [markdown]
# ## 5. Efforts along the path
#
# The joint efforts of the nominal plant along the path, ρ(t) = J⁻ᵀ(M μ̈ + C μ̇ + g),
# sampled at the control period (1 ms) from the path's analytic derivatives. `efforts`
# takes several designs at once (a `GeometryBatch`); here the polygon design and
# `paper-W3`, whose efforts blow up where the path crosses the singularity.

# %%
samples = TaskSamples.from_path(polygon)
eff = efforts(samples, GeometryBatch.of([geom, w3]))
for k, label in enumerate(("polygon design", "paper-W3")):
    print(f"{label:15s} peak torque {eff.peak_torque[k]:10.4g} N m, peak force {eff.peak_force[k]:10.4g} N")

# %% [markdown]
# ## 6. A closed-loop run
#
# `simulate` runs one closed loop, compiled: a control period Ts = 1 ms with a
# zero-order hold, one RK4 step of the task-space plant per period, and the controller
# PC (eq. 38: passivity-based with an observer), whose model has every mass and inertia
# times 0.9 and no friction. `Disturbances.off()` is the deterministic mode (no
# measurement noise, no process noise, no external disturbance; friction stays), whose
# result is the same on every machine. κ_rms and φ_rms are eqs. 39–40, over every
# sample, the start included.

# %%
run = rprs.simulate(polygon, "pc", geom, disturbances=Disturbances.off())
print(f"casadi plant: completed {run.completed}, crossings {run.singular_crossings}")
print(f"casadi plant: kappa_rms = {run.kappa_rms_mm:.5f} mm, phi_rms = {run.phi_rms_deg:.5f} deg")
print("peak |rho| per joint (N m x 3, N x 3):", run.peak_rho)

# %% [markdown]
# A result plots and tabulates itself, as python-control's do: `run.plot()` draws the path
# from above, the pose errors and the joint efforts against time (crossings and a stop
# marked), and `run.to_pandas()` is its time series, with each column's unit in
# `df.attrs["units"]`.

# %%
df = run.to_pandas()
print(f"time series: {len(df)} rows; {df.attrs['units']['rho_th1']} and {df.attrs['units']['rho_d1']} for rho")
run.plot()
plt.show()

# %% [markdown]
# ## 7. The same run on MuJoCo
#
# `plant="mujoco"` swaps the task-space model for MuJoCo's multibody engine: the same
# robot built as a closed chain (each spherical joint an equality constraint), driven
# through its six joints with ρ = J⁻ᵀτ and the same joint friction. The controller is
# the same compiled law. The two plants are independent formulations of the same
# physics, so the runs should agree closely.

# %%
mj = rprs.simulate(polygon, "pc", geom, plant="mujoco", disturbances=Disturbances.off())
assert mj.mu is not None  # None only for a run streamed to a file (out=)
assert mj.kappa_rms_mm is not None and run.kappa_rms_mm is not None  # None only for a one-sample run
dp = np.linalg.norm(mj.mu[:, :3] - run.mu[:, :3], axis=1)  # m, sample by sample
violation = mj.info["max_constraint_violation_m"]
print(f"mujoco plant: completed {mj.completed}, crossings {mj.singular_crossings}")
print(f"mujoco plant: kappa_rms = {mj.kappa_rms_mm:.5f} mm, phi_rms = {mj.phi_rms_deg:.5f} deg")
print(f"kappa_rms relative difference: {abs(mj.kappa_rms_mm / run.kappa_rms_mm - 1):.2%}")
print(f"largest position difference between the plants: {dp.max() * 1e6:.2f} um")
print(f"largest constraint violation in MuJoCo: {violation * 1e6:.3f} um")

# %%
fig, ax = plt.subplots()
ax.semilogy(run.t, run.position_error * 1e3, lw=1.5, label="casadi plant")
ax.semilogy(mj.t, mj.position_error * 1e3, "--", lw=1, label="mujoco plant")
ax.semilogy(run.t, dp * 1e3, lw=1, label="difference between the plants")
ax.set(xlabel="t (s)", ylabel="mm", ylim=(1e-7, 10), title="PC on the polygon design: position error on both plants")
ax.legend()
plt.show()

# %% [markdown]
# ## 8. Your own control law
#
# A control law is a Python function of CasADi expressions, wrapped in a `ControlLaw`. It is
# given a `Terms` object `t`: what the controller measured (`t.mu`, `t.dmu`), the reference
# (`t.mu_r`, `t.dmu_r`, `t.ddmu_r`), the law's own state and parameters (`t.state`, `t.p`), the
# period `t.Ts`, and the robot's model terms at the measured pose with the controller's
# inertias (`t.M`, `t.C_dmu`, `t.g`, `t.J`). It returns the task-space effort. Here is a
# sliding-mode law with a boundary layer, which the package does not have: computed torque on
# the sliding variable s = de + Λe, plus K·tanh(s/φ). The toolkit compiles it into the same
# closed loop as the paper's laws (CTC, PCWO and PC are three `ControlLaw`s), on either plant,
# and exports it as the same dependency-free C, which then runs inside the compiled loop.


# %%
def sliding_mode(t):
    """Sliding-mode control with a boundary layer."""
    e, de = t.mu_r - t.mu, t.dmu_r - t.dmu
    s = de + t.p["Lam"] * e
    a = t.ddmu_r + t.p["Lam"] * de + t.p["K"] * ca.tanh(s / t.p["phi"])
    return t.M @ a + t.C_dmu + t.g


SMC = ControlLaw("smc", sliding_mode, params={"Lam": [20.0] * 6, "K": [2.0] * 6, "phi": [0.05] * 6})
mine = {
    plant: rprs.simulate(polygon, SMC, geom, plant=plant, disturbances=Disturbances.off())
    for plant in ("casadi", "mujoco")
}
for plant, r in mine.items():
    print(f"sliding mode, {plant} plant: completed {r.completed}, kappa_rms = {r.kappa_rms_mm:.5f} mm")
with tempfile.TemporaryDirectory() as tmp:
    rprs.export_controller(f"{tmp}/smc", SMC, geom, steps=200)
    c_law = load_law(f"{tmp}/smc", "smc", geom)
    in_c = rprs.simulate(polygon, SMC, geom, disturbances=Disturbances.off(), law=c_law)
diff = abs(in_c.kappa_rms_mm / mine["casadi"].kappa_rms_mm - 1)
same = diff < 1e-12
kappa_c = f"{in_c.kappa_rms_mm:.5f}"
print(f"the exported C law in the loop: kappa_rms = {kappa_c} mm (relative difference below 1e-12: {same})")

# %% [markdown]
# ## Where to go from here
#
# The same steps from the command line (angles in degrees there, JSON in SI):
#
# ```console
# $ rprs ik --pose 0.05 0 0.2 0 0 0
# $ rprs reach --workspace W1 --design paper-W3
# $ rprs optimize --workspace W1
# $ rprs optimize --path polygon --out results/polygon.json
# $ rprs effort --path polygon --design results/polygon.json
# $ rprs simulate --path polygon --controller pc --design results/polygon.json --no-noise
# $ rprs simulate --path polygon --controller pc --design results/polygon.json --no-noise --plant mujoco
# $ rprs simulate --path polygon --controller docs/examples/mylaws.py:SMC --design results/polygon.json
# ```
#
# The [API reference](dynamics.md) documents every function used here, and the studies
# (`python -m studies.table1`, `studies.table4`, ...) regenerate the paper's tables and
# figures.
