/* The MuJoCo co-simulation loop of rprs.control.mujoco_plant, in C, for any robot and any law.
 *
 * One call runs a chunk of control periods: measure the platform, run the controller, record,
 * stop where the controller's stop flag is set, apply the actuators' efforts and the friction,
 * mj_step. It does what MujocoPlant's Python loop does, in the same order and with the same
 * arithmetic, so that both give the same numbers; only the Python around each step is gone.
 * The stop rule itself (rprs.control.stop.stops) is part of the generated code: this file only
 * reads its flag.
 *
 * Two builds of this file:
 * - the law compiled in (default): the controller is one CasADi-generated function,
 *   mujoco_controller (rprs.control.mujoco_plant.mujoco_controller), with the law inside;
 * - an exported law (-DRPRS_EXTERNAL_LAW): the generated mujoco_measure and mujoco_act
 *   (rprs.control.mujoco_plant.external_parts) around the exported C law's own rprs_<c>_step
 *   and rprs_<c>_last_eta, called through the pointers handed in: the law runs as firmware
 *   would run it, inside the loop.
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

/* CasADi-generated functions use CasADi's default types: casadi_real is double, casadi_int is
 * long long int. */
typedef int (*generated_fn)(const double** arg, double** res, long long int* iw, double* w, int mem);
typedef int (*generated_work_fn)(long long int* sz_arg, long long int* sz_res, long long int* sz_iw,
                                 long long int* sz_w);

/* The MuJoCo version of the headers this file was compiled with, to compare with mj_version(). */
int rprs_mujoco_loop_version(void) { return mjVERSION_HEADER; }

/* The work of one generated function: its argument and result pointer arrays and its work arrays. */
typedef struct {
  const double** arg;
  double** res;
  long long int* iw;
  double* w;
} work;

static void work_free(work* x) { free(x->arg), free(x->res), free(x->iw), free(x->w); }

static int work_alloc(work* x, generated_work_fn size, long long int n_arg, long long int n_res) {
  long long int sz_arg, sz_res, sz_iw, sz_w;
  size(&sz_arg, &sz_res, &sz_iw, &sz_w);
  x->arg = malloc((sz_arg > n_arg ? sz_arg : n_arg) * sizeof(*x->arg));
  x->res = malloc((sz_res > n_res ? sz_res : n_res) * sizeof(*x->res));
  x->iw = malloc((sz_iw > 0 ? sz_iw : 1) * sizeof(*x->iw));
  x->w = malloc((sz_w > 0 ? sz_w : 1) * sizeof(*x->w));
  if (!x->arg || !x->res || !x->iw || !x->w) {
    work_free(x);
    return -1;
  }
  return 0;
}

/* Measure: P, the quaternion (w x y z), the free joint's linear (world) and angular (body) velocity. */
static void measure(const mjData* d, int body, int free_dof, double meas[13]) {
  int i;
  for (i = 0; i < 3; i++) meas[i] = d->xpos[3 * body + i];
  for (i = 0; i < 4; i++) meas[3 + i] = d->xquat[4 * body + i];
  for (i = 0; i < 6; i++) meas[7 + i] = d->qvel[free_dof + i];
}

/* As the Python loop's max(running, numpy max): a NaN makes the step's maximum NaN, and a NaN
 * never replaces the running maximum. */
static void track_violation(const mjData* d, double* running) {
  double top = 0.0;
  int i, nan = 0;
  if (!d->nefc) return;
  for (i = 0; i < d->nefc; i++) {
    double a = fabs(d->efc_pos[i]);
    if (isnan(a)) nan = 1;
    else if (a > top) top = a;
  }
  if (!nan && top > *running) *running = top;
}

/* Hold the actuators' efforts u and the joints' friction over the next step, and take it. */
static void act_and_step(const mjModel* m, mjData* d, const int* act, const double* fric, const double u[6]) {
  const double *b = fric, *fc = fric + 6, v_s = fric[12];
  int i;
  for (i = 0; i < 6; i++) {
    double qd = d->qvel[act[i]];
    d->ctrl[i] = u[i];
    d->qfrc_applied[act[i]] = -(b[i] * qd + fc[i] * tanh(qd / v_s));
  }
  mj_step(m, d);
}

/* The arguments both loops share:
 *
 * ref (n x 18), noise (n x 12), dist (n x 6): the step inputs, row-major, one row a period.
 * idx: the platform body id, the free joint's first dof, the law's state size, then the six
 *      actuated dofs (the robot's joints in order: the order of the six motors and of rho).
 * fric: b (6), fc (6), v_s, rho_limit.
 * state: s0 (0 until set), whether s0 is set (0 or 1), the largest |efc_pos| so far (m), then
 *        the law's state (idx[2] doubles; the exported law keeps its own); read and updated, so
 *        that a run continues over chunks.
 * MU, DMU, TAU, ETA, RHO (n x 6) and S (n): what the Python loop records, written row by row.
 * stopped: set to 1 when the stop flag ended the chunk, else 0.
 *
 * Each returns the number of periods recorded (k + 1 when the stop rule fired at period k), or -1
 * when the generated code's work memory could not be allocated.
 */

#ifndef RPRS_EXTERNAL_LAW

/* The generated controller: arguments meas, noise, ref, state, geo, p_hat, gains, dist, s0,
 * rho_limit; results u, rho, tau_c, state_next, eta_hat, mu, dmu, s, stop. */
int mujoco_controller(const double** arg, double** res, long long int* iw, double* w, int mem);
int mujoco_controller_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);
int mujoco_controller_checkout(void);
void mujoco_controller_release(int mem);

/* geo, p_hat, gains: the controller's constant inputs. */
int rprs_mujoco_loop(const mjModel* m, mjData* d, int n, const double* ref, const double* noise,
                     const double* dist, const double* geo, const double* p_hat, const double* gains,
                     const int* idx, const double* fric, double* state, double* MU, double* DMU, double* TAU,
                     double* ETA, double* RHO, double* S, int* stopped) {
  work c;
  const int body = idx[0], free_dof = idx[1], n_state = idx[2];
  const int* act = idx + 3;
  double* law_state = state + 3;
  double* next = malloc((n_state > 0 ? n_state : 1) * sizeof(*next));
  double meas[13], u[6], flag;
  int mem, k, i, recorded = n;
  if (!next || work_alloc(&c, mujoco_controller_work, 10, 9)) {
    free(next);
    return -1;
  }
  mem = mujoco_controller_checkout();
  *stopped = 0;
  c.arg[0] = meas, c.arg[3] = law_state, c.arg[4] = geo, c.arg[5] = p_hat, c.arg[6] = gains;
  c.arg[8] = state, c.arg[9] = fric + 13; /* s0 (0 until set: nothing has crossed yet), rho_limit */
  c.res[0] = u, c.res[3] = next, c.res[8] = &flag;
  for (k = 0; k < n; k++) {
    measure(d, body, free_dof, meas);
    c.arg[1] = noise + 12 * k, c.arg[2] = ref + 18 * k, c.arg[7] = dist + 6 * k;
    /* The controller writes its records straight into the output rows. */
    c.res[1] = RHO + 6 * k, c.res[2] = TAU + 6 * k, c.res[4] = ETA + 6 * k, c.res[5] = MU + 6 * k;
    c.res[6] = DMU + 6 * k, c.res[7] = S + k;
    mujoco_controller(c.arg, c.res, c.iw, c.w, mem);
    for (i = 0; i < n_state; i++) law_state[i] = next[i];
    track_violation(d, state + 2);
    if (state[1] == 0.0) state[0] = S[k], state[1] = 1.0;
    if (flag != 0.0) {
      *stopped = 1, recorded = k + 1; /* this sample shows why; the harness's guard names it */
      break;
    }
    act_and_step(m, d, act, fric, u);
  }
  mujoco_controller_release(mem);
  work_free(&c);
  free(next);
  return recorded;
}

#else

/* The generated parts around an exported law:
 * mujoco_measure: meas, noise -> mu_m, dmu_m, mu, dmu;
 * mujoco_act: mu_m, mu, tau_c, dist, geo, s0, rho_limit -> u, rho, s, stop. */
int mujoco_measure(const double** arg, double** res, long long int* iw, double* w, int mem);
int mujoco_measure_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);
int mujoco_act(const double** arg, double** res, long long int* iw, double* w, int mem);
int mujoco_act_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);

/* The exported law's calls (rprs_<c>.h): rprs_<c>_step and rprs_<c>_last_eta. */
typedef int (*law_step_fn)(const double mu_meas[6], const double dmu_meas[6], const double ref[18], double* state,
                           double tau[6], double rho[6]);
typedef void (*law_eta_fn)(double eta[6]);

/* step, last_eta, law_state: the exported law's two calls and its state (its own array);
 * codes (n): each step's return code; geo: the design, for the effort map and s. */
int rprs_mujoco_loop_external(const mjModel* m, mjData* d, int n, const double* ref, const double* noise,
                              const double* dist, const double* geo, law_step_fn step, law_eta_fn last_eta,
                              double* law_state, const int* idx, const double* fric, double* state, double* MU,
                              double* DMU, double* TAU, double* ETA, double* RHO, double* S, int* codes,
                              int* stopped) {
  work me, ac;
  const int body = idx[0], free_dof = idx[1];
  const int* act = idx + 3;
  double meas[13], mu_m[6], dmu_m[6], rho_law[6], u[6], flag;
  int k, recorded = n;
  if (work_alloc(&me, mujoco_measure_work, 2, 4)) return -1;
  if (work_alloc(&ac, mujoco_act_work, 7, 4)) {
    work_free(&me);
    return -1;
  }
  *stopped = 0;
  me.arg[0] = meas, me.res[0] = mu_m, me.res[1] = dmu_m;
  ac.arg[0] = mu_m, ac.arg[4] = geo, ac.arg[5] = state, ac.arg[6] = fric + 13;
  ac.res[0] = u, ac.res[3] = &flag;
  for (k = 0; k < n; k++) {
    measure(d, body, free_dof, meas);
    me.arg[1] = noise + 12 * k;
    me.res[2] = MU + 6 * k, me.res[3] = DMU + 6 * k;
    mujoco_measure(me.arg, me.res, me.iw, me.w, 0);
    codes[k] = step(mu_m, dmu_m, ref + 18 * k, law_state, TAU + 6 * k, rho_law);
    last_eta(ETA + 6 * k);
    ac.arg[1] = MU + 6 * k, ac.arg[2] = TAU + 6 * k, ac.arg[3] = dist + 6 * k;
    ac.res[1] = RHO + 6 * k, ac.res[2] = S + k;
    mujoco_act(ac.arg, ac.res, ac.iw, ac.w, 0);
    track_violation(d, state + 2);
    if (state[1] == 0.0) state[0] = S[k], state[1] = 1.0;
    if (flag != 0.0) {
      *stopped = 1, recorded = k + 1;
      break;
    }
    act_and_step(m, d, act, fric, u);
  }
  work_free(&me);
  work_free(&ac);
  return recorded;
}

#endif
