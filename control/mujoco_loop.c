/* The MuJoCo co-simulation loop of rprs.control.mujoco_plant, in C, for any robot.
 *
 * One call runs a chunk of control periods: measure the platform, call the CasADi-generated
 * controller (compiled into the same library: each robot's loop is its own library), record,
 * stop where the controller's stop flag is set, apply the actuators' efforts and the friction,
 * mj_step. It does what MujocoPlant's Python loop does, in the same order and with the same
 * arithmetic, so that both give the same numbers; only the Python around each step is gone.
 * The stop rule itself (rprs.control.stop.stops) is part of the generated controller: this
 * file only reads its flag.
 *
 * Built by rprs.dynamics.codegen with MuJoCo's headers and linked to the libmujoco of the
 * installed mujoco wheel, the same library the Python bindings use (so the mjModel and mjData
 * pointers handed in are that library's own structs).
 *
 * MuJoCo's warnings (an unstable state, which it resets) print as they do under the bindings.
 * An mju_error inside mj_step would end the process here (MuJoCo's default handler), where the
 * bindings raise mujoco.FatalError; mj_step's errors are its mjData arena running out, which
 * these models' fixed size (3 equality connects of the 3-RPRS, 6 of the 6-UPS; no contacts) does
 * not reach.
 */

#include <math.h>
#include <stdlib.h>

#include <mujoco/mujoco.h>

/* The generated controller (rprs.control.mujoco_plant.mujoco_controller), with CasADi's
 * default types: casadi_real is double, casadi_int is long long int. Its arguments: meas, noise,
 * ref, E, Z, geo, p_hat, gains, dist, s0, rho_limit; its results: u, rho, tau_c, E_next, Z_next,
 * eta_hat, mu, dmu, s, stop. */
int mujoco_controller(const double** arg, double** res, long long int* iw, double* w, int mem);
int mujoco_controller_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);
int mujoco_controller_checkout(void);
void mujoco_controller_release(int mem);

/* The MuJoCo version of the headers this file was compiled with, to compare with mj_version(). */
int rprs_mujoco_loop_version(void) { return mjVERSION_HEADER; }

/* Run up to n control periods from the state in d.
 *
 * ref (n x 18), noise (n x 12), dist (n x 6): the step inputs, row-major, one row a period.
 * geo, p_hat, gains: the controller's constant inputs.
 * idx: the platform body id, the free joint's first dof, then the six actuated dofs
 *      (the robot's joints in order: the order of the six motors and of rho).
 * fric: b (6), fc (6), v_s, rho_limit.
 * state: E (6), Z (6), s0 (0 until set), whether s0 is set (0 or 1), the largest |efc_pos| so far
 *        (m); read and updated, so that a run continues over chunks.
 * MU, DMU, TAU, ETA, RHO (n x 6) and S (n): what the Python loop records, written row by row.
 * stopped: set to 1 when the controller's stop flag ended the chunk, else 0.
 *
 * Returns the number of periods recorded (k + 1 when the stop rule fired at period k), or -1
 * when the controller's work memory could not be allocated.
 */
int rprs_mujoco_loop(const mjModel* m, mjData* d, int n, const double* ref, const double* noise,
                     const double* dist, const double* geo, const double* p_hat, const double* gains,
                     const int* idx, const double* fric, double* state, double* MU, double* DMU, double* TAU,
                     double* ETA, double* RHO, double* S, int* stopped) {
  long long int sz_arg, sz_res, sz_iw, sz_w;
  mujoco_controller_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const double** arg = malloc((sz_arg > 11 ? sz_arg : 11) * sizeof(*arg));
  double** res = malloc((sz_res > 10 ? sz_res : 10) * sizeof(*res));
  long long int* iw = malloc((sz_iw > 0 ? sz_iw : 1) * sizeof(*iw));
  double* w = malloc((sz_w > 0 ? sz_w : 1) * sizeof(*w));
  if (!arg || !res || !iw || !w) {
    free(arg), free(res), free(iw), free(w);
    return -1;
  }
  const int body = idx[0], free_dof = idx[1];
  const int* act = idx + 2;
  const double *b = fric, *fc = fric + 6, v_s = fric[12];
  double *E = state, *Z = state + 6;
  double meas[13], u[6], E_next[6], Z_next[6], flag;
  int mem = mujoco_controller_checkout();
  int k, i, recorded = n;
  *stopped = 0;
  arg[0] = meas, arg[3] = E, arg[4] = Z, arg[5] = geo, arg[6] = p_hat, arg[7] = gains;
  arg[9] = state + 12, arg[10] = fric + 13; /* s0 (0 until set: nothing has crossed yet), rho_limit */
  res[0] = u, res[3] = E_next, res[4] = Z_next, res[9] = &flag;
  for (k = 0; k < n; k++) {
    /* Measure: P, the quaternion (w x y z), the free joint's linear (world) and angular (body) velocity. */
    for (i = 0; i < 3; i++) meas[i] = d->xpos[3 * body + i];
    for (i = 0; i < 4; i++) meas[3 + i] = d->xquat[4 * body + i];
    for (i = 0; i < 6; i++) meas[7 + i] = d->qvel[free_dof + i];
    arg[1] = noise + 12 * k, arg[2] = ref + 18 * k, arg[8] = dist + 6 * k;
    /* The controller writes its records straight into the output rows. */
    res[1] = RHO + 6 * k, res[2] = TAU + 6 * k, res[5] = ETA + 6 * k, res[6] = MU + 6 * k, res[7] = DMU + 6 * k;
    res[8] = S + k;
    mujoco_controller(arg, res, iw, w, mem);
    for (i = 0; i < 6; i++) E[i] = E_next[i], Z[i] = Z_next[i];
    if (d->nefc) {
      /* As the Python loop's max(running, numpy max): a NaN makes the step's maximum NaN, and a NaN
       * never replaces the running maximum. */
      double top = 0.0;
      int nan = 0;
      for (i = 0; i < d->nefc; i++) {
        double a = fabs(d->efc_pos[i]);
        if (isnan(a)) nan = 1;
        else if (a > top) top = a;
      }
      if (!nan && top > state[14]) state[14] = top;
    }
    if (state[13] == 0.0) state[12] = S[k], state[13] = 1.0;
    if (flag != 0.0) {
      *stopped = 1, recorded = k + 1; /* this sample shows why; the harness's guard names it */
      break;
    }
    for (i = 0; i < 6; i++) {
      double qd = d->qvel[act[i]];
      d->ctrl[i] = u[i];
      d->qfrc_applied[act[i]] = -(b[i] * qd + fc[i] * tanh(qd / v_s));
    }
    mj_step(m, d);
  }
  mujoco_controller_release(mem);
  free(arg), free(res), free(iw), free(w);
  return recorded;
}
