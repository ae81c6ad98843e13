/* The task-space plant's loop around an exported control law, in C (rprs.control.plants.CasadiPlant).
 *
 * One call runs a chunk of control periods: measure (the true state plus the measurement noise),
 * call the exported law's own rprs_<c>_step and rprs_<c>_last_eta through the pointers handed in,
 * as firmware would run it, and take one RK4 step of the plant with the CasADi-generated
 * plant_step (rprs.control.plants.plant_step), compiled into the same library. It does what
 * CasadiPlant's Python loop around such a law does, in the same order and with the same
 * arithmetic, so that both give the same numbers.
 */

#include <stdlib.h>

/* The generated plant step, with CasADi's default types (casadi_real is double, casadi_int is
 * long long int): arguments x, mu_m, tau_c, dist, geo, p, fr; results x_next, rho, s. */
int plant_step(const double** arg, double** res, long long int* iw, double* w, int mem);
int plant_step_work(long long int* sz_arg, long long int* sz_res, long long int* sz_iw, long long int* sz_w);

/* The exported law's calls (rprs_<c>.h): rprs_<c>_step and rprs_<c>_last_eta. */
typedef int (*law_step_fn)(const double mu_meas[6], const double dmu_meas[6], const double ref[18], double* state,
                           double tau[6], double rho[6]);
typedef void (*law_eta_fn)(double eta[6]);

/* Run n control periods from the plant state x (12: mu, dmu), which is advanced in place.
 *
 * ref (n x 18), noise (n x 12), dist (n x 6): the step inputs, row-major, one row a period.
 * geo, p, fr: the design, the true plant's inertias and its friction.
 * step, last_eta, law_state: the exported law's two calls and its state (its own array).
 * X (n x 12): the state at the start of each period; TAU, ETA, RHO (n x 6), S (n): what the Python
 * loop records; codes (n): each step's return code.
 *
 * Returns n, or -1 when the generated code's work memory could not be allocated.
 */
int rprs_plant_loop_external(int n, const double* ref, const double* noise, const double* dist, const double* geo,
                             const double* p, const double* fr, law_step_fn step, law_eta_fn last_eta,
                             double* law_state, double* x, double* X, double* TAU, double* ETA, double* RHO,
                             double* S, int* codes) {
  long long int sz_arg, sz_res, sz_iw, sz_w;
  const double** arg;
  double **res, *w, mu_m[6], dmu_m[6], rho_law[6], x_next[12];
  long long int* iw;
  int k, i;
  plant_step_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = malloc((sz_arg > 7 ? sz_arg : 7) * sizeof(*arg));
  res = malloc((sz_res > 3 ? sz_res : 3) * sizeof(*res));
  iw = malloc((sz_iw > 0 ? sz_iw : 1) * sizeof(*iw));
  w = malloc((sz_w > 0 ? sz_w : 1) * sizeof(*w));
  if (!arg || !res || !iw || !w) {
    free(arg), free(res), free(iw), free(w);
    return -1;
  }
  arg[0] = x, arg[1] = mu_m, arg[4] = geo, arg[5] = p, arg[6] = fr;
  res[0] = x_next;
  for (k = 0; k < n; k++) {
    for (i = 0; i < 12; i++) X[12 * k + i] = x[i];
    for (i = 0; i < 6; i++) mu_m[i] = x[i] + noise[12 * k + i], dmu_m[i] = x[6 + i] + noise[12 * k + 6 + i];
    codes[k] = step(mu_m, dmu_m, ref + 18 * k, law_state, TAU + 6 * k, rho_law);
    last_eta(ETA + 6 * k);
    arg[2] = TAU + 6 * k, arg[3] = dist + 6 * k;
    res[1] = RHO + 6 * k, res[2] = S + k;
    plant_step(arg, res, iw, w, 0);
    for (i = 0; i < 12; i++) x[i] = x_next[i];
  }
  free(arg), free(res), free(iw), free(w);
  return n;
}
