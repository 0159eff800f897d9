// The built-in HE-PTU controllers' laws (docs/reference/controllers.md): the `optimized`
// controller's quasi-static choice of u_HE-PTU among its candidate ratios (Eqs. 1-23 reduced
// to what the choice needs: the torque split by safeguarded Newton or bisection, each
// candidate's feasibility, smallest WMI, eta_vmp, slip and brake loss, and the rule among
// them), the `adaptive` controller's EKF/RLS estimator of mu_px and k on Eq. 15, and the
// control instant that uses them (the demand filter, the oracle's or the estimates' mu_px and
// k per wheel, the choice, the clip to [u_lock, u_max]); and the torque-vectoring rear axle's
// SlipYawVectoring law (controllers/vectoring.py).
//
// Op for op as hemob_mj/physics/quasistatic.py (_qs_slip ... qs_choose) and
// controllers/adaptive.py (estimate_step), built with -ffp-contract=off: they agree to rounding
// (the choice to the same candidate; tests/test_plugin_controllers.py). Plain functions of
// numbers, called by vehicle.c's stage_instant at the driver's control instants.
#include <math.h>
#include <string.h>

#include "hemob.h"
#include "laws.h"

#define QS_EDGE (1.0 - 1e-9)
#define QS_NEWTON_MAX 80       // Newton's iterations at most (quasistatic.QS_NEWTON_MAX)
#define QS_SLOPE_CHANGE 0.01   // quasistatic.QS_SLOPE_CHANGE

// Eq. 15 inverted at wheel force f (clipped a hair inside mu*R_z): the slip
double hm_qs_slip(double f, double mu, double r_z, double k) {
  const double fmax = mu * r_z * QS_EDGE;
  f = hm_min(hm_max(f, -fmax), fmax);
  const double ratio = hm_min(fabs(f) / (mu * r_z), 1.0);
  return hm_sign(f) * -log1p(-ratio) / k;
}

// wheel speed per unit V_x from the slip definition (driving / braking branch)
double hm_qs_g(double s, double r) {
  if (s >= 0) return 1.0 / (r * (1.0 - hm_min(s, QS_EDGE)));
  return (1.0 + s) / r;
}

// the mean omega/V_x of the axle of wheels i0, i0+1 carrying axle torque T (open differential)
double hm_qs_axle_g(double T, const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                    int i0) {
  const double s0 = hm_qs_slip(T / (2.0 * r_w[i0]), mu[i0], r_z[i0], k[i0]);
  const double s1 = hm_qs_slip(T / (2.0 * r_w[i0 + 1]), mu[i0 + 1], r_z[i0 + 1], k[i0 + 1]);
  return (hm_qs_g(s0, r_w[i0]) + hm_qs_g(s1, r_w[i0 + 1])) / 2.0;
}

void hm_qs_setup(const double r_z[4], const double mu[4], const double k[4], const double r_w[4], double u_fd,
                 double K, double u_lock, hm_qs_shared* out) {
  out->a_f = 1.0 / (2.0 * r_w[0]) + 1.0 / (2.0 * r_w[1]);
  out->a_r = 1.0 / (2.0 * r_w[2]) + 1.0 / (2.0 * r_w[3]);
  out->Tf_max = 2.0 * hm_min(mu[0] * r_z[0] * r_w[0], mu[1] * r_z[1] * r_w[1]);
  out->Tr_max = 2.0 * hm_min(mu[2] * r_z[2] * r_w[2], mu[3] * r_z[3] * r_w[3]);
  const double K1 = mu[0] * r_z[0] * k[0] + mu[1] * r_z[1] * k[1];
  const double K2 = mu[2] * r_z[2] * k[2] + mu[3] * r_z[3] * k[3];
  const double r1 = (r_w[0] + r_w[1]) / 2.0;
  const double r2 = (r_w[2] + r_w[3]) / 2.0;
  out->ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2));
  out->g_f = u_lock * u_fd / (1.0 + K);
}

// d(omega/V_x)/dT of one wheel at axle torque T (zero where the force or the slip is clipped)
double hm_qs_wheel_dg(double T, double r_z, double mu, double k, double r) {
  const double F = T / (2.0 * r);
  const double murz = mu * r_z;
  if (fabs(F) >= murz * QS_EDGE) return 0.0;
  const double s = hm_sign(F) * -log1p(-hm_min(fabs(F) / murz, 1.0)) / k;
  const double ds_dF = 1.0 / (k * (murz - fabs(F)));
  if (s >= 0) {
    if (s >= QS_EDGE) return 0.0;
    return ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s));
  }
  return ds_dF / (2.0 * r) / r;
}

// (omega/V_x, its derivative in T) of one wheel from one slip: out[0], out[1]
void hm_qs_wheel_gdg(double T, double r_z, double mu, double k, double r, double out[2]) {
  const double F = T / (2.0 * r);
  const double murz = mu * r_z;
  const double fmax = murz * QS_EDGE;
  const double f = hm_min(hm_max(F, -fmax), fmax);
  const double s = hm_sign(f) * -log1p(-hm_min(fabs(f) / murz, 1.0)) / k;
  out[0] = hm_qs_g(s, r);
  out[1] = 0.0;
  if (fabs(F) >= fmax) return;
  const double ds_dF = 1.0 / (k * (murz - fabs(F)));
  if (s >= 0) {
    if (s >= QS_EDGE) return;
    out[1] = ds_dF / (2.0 * r) / (r * (1.0 - s) * (1.0 - s));
    return;
  }
  out[1] = ds_dF / (2.0 * r) / r;
}

// h = g_front(T_f) - g_rear(T_r)/u at front axle torque tf, T_r the rest of the demand clipped
double hm_qs_h(double tf, const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
               double f_total, double ub, double a_f, double a_r, double Tr_max) {
  const double tr = hm_min(hm_max((f_total - tf * a_f) / a_r, -Tr_max * QS_EDGE), Tr_max * QS_EDGE);
  return hm_qs_axle_g(tf, r_z, mu, k, r_w, 0) - hm_qs_axle_g(tr, r_z, mu, k, r_w, 2) / ub;
}

static void root(hm_qs_root* out, double x, double g0, double g1, double g2, double g3, int known) {
  out->x = x;
  out->g[0] = g0, out->g[1] = g1, out->g[2] = g2, out->g[3] = g3;
  out->known = known;
}

// the front axle torque at which g_front = g_rear/u (bisection for iterations > 0, else
// safeguarded Newton from x0), with the four wheels' omega/V_x there where known
void hm_qs_solve(const double r_z[4], const double mu[4], const double k[4], const double r_w[4], double f_total,
                 double ub, int iterations, double a_f, double a_r, double Tf_max, double Tr_max, double x0,
                 hm_qs_root* out) {
  double lo = -Tf_max * QS_EDGE;
  double hi = Tf_max * QS_EDGE;
  if (iterations > 0) {
    for (int it = 0; it < iterations; it++) {
      const double mid = 0.5 * (lo + hi);
      if (hm_qs_h(mid, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max) > 0)
        hi = mid;
      else
        lo = mid;
    }
    root(out, 0.5 * (lo + hi), 0.0, 0.0, 0.0, 0.0, 0);
    return;
  }
  const double tol = 1e-14 * (hi - lo);
  double x = isfinite(x0) ? hm_min(hm_max(x0, lo), hi) : 0.0;
  const double ratio = a_f / a_r;
  double dh_last = NAN;
  double w0[2], w1[2], w2[2], w3[2];
  for (int it = 0; it < QS_NEWTON_MAX; it++) {
    const double tr_raw = (f_total - x * a_f) / a_r;
    const double tr = hm_min(hm_max(tr_raw, -Tr_max * QS_EDGE), Tr_max * QS_EDGE);
    hm_qs_wheel_gdg(x, r_z[0], mu[0], k[0], r_w[0], w0);
    hm_qs_wheel_gdg(x, r_z[1], mu[1], k[1], r_w[1], w1);
    hm_qs_wheel_gdg(tr, r_z[2], mu[2], k[2], r_w[2], w2);
    hm_qs_wheel_gdg(tr, r_z[3], mu[3], k[3], r_w[3], w3);
    const double h = (w0[0] + w1[0]) / 2.0 - (w2[0] + w3[0]) / 2.0 / ub;
    double dh = 0.5 * (w0[1] + w1[1]);
    if (tr == tr_raw) dh += ratio * 0.5 * (w2[1] + w3[1]) / ub;
    if (h > 0)
      hi = x;
    else
      lo = x;
    double step = dh > 0.0 ? h / dh : NAN;
    if (fabs(step) <= tol) {
      const double xc = x - step;
      if (h == 0.0 || fabs(dh - dh_last) <= QS_SLOPE_CHANGE * dh) {
        root(out, xc, w0[0], w1[0], w2[0], w3[0], xc == x && tr == tr_raw);
        return;
      }
      const double xv = step > 0 ? xc - tol : xc + tol;
      const double hv = hm_qs_h(xv, r_z, mu, k, r_w, f_total, ub, a_f, a_r, Tr_max);
      if (hv == 0.0 || (hv > 0) != (h > 0)) {
        root(out, xc, w0[0], w1[0], w2[0], w3[0], xc == x && tr == tr_raw);
        return;
      }
      if (hv > 0)
        hi = hm_min(hi, xv);
      else
        lo = hm_max(lo, xv);
      step = NAN;
    }
    dh_last = dh;
    double xn = x - step;
    if (!(lo < xn && xn < hi)) xn = 0.5 * (lo + hi);
    if (hi - lo <= tol) {
      root(out, xn, 0.0, 0.0, 0.0, 0.0, 0);
      return;
    }
    x = xn;
  }
  root(out, x, 0.0, 0.0, 0.0, 0.0, 0);
}

double hm_qs_split(const double r_z[4], const double mu[4], const double k[4], const double r_w[4], double f_total,
                   double ub, int iterations, double a_f, double a_r, double Tf_max, double Tr_max, double x0) {
  hm_qs_root r;
  hm_qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, a_f, a_r, Tf_max, Tr_max, x0, &r);
  return r.x;
}

// one candidate u = ub: feasible, smallest WMI, eta_vmp, slip and brake loss / V_x, T_f
void hm_qs_candidate(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                     double f_total, double ub, double u_fd, double K, double u_lock, int iterations,
                     const hm_qs_shared* sh, double x0, hm_qs_cand* out) {
  hm_qs_root rt;
  hm_qs_solve(r_z, mu, k, r_w, f_total, ub, iterations, sh->a_f, sh->a_r, sh->Tf_max, sh->Tr_max, x0, &rt);
  const double Tf = rt.x;
  const double Tr = (f_total - Tf * sh->a_f) / sh->a_r;
  double F[4] = {Tf / (2.0 * r_w[0]), Tf / (2.0 * r_w[1]), Tr / (2.0 * r_w[2]), Tr / (2.0 * r_w[3])};
  double q[4] = {rt.g[0], rt.g[1], rt.g[2], rt.g[3]};
  if (!rt.known)
    for (int i = 0; i < 4; i++) q[i] = hm_qs_g(hm_qs_slip(F[i], mu[i], r_z[i], k[i]), r_w[i]);
  const double gf = (q[0] + q[1]) / 2.0;
  const double gr = (q[2] + q[3]) / 2.0;
  int ok = fabs(Tf) < sh->Tf_max && fabs(Tr) < sh->Tr_max;
  const double w0 = u_fd * gr;
  ok = ok && fabs(gf * ub - gr) <= 1e-8 + 1e-6 * fabs(gr);
  const double t_b = K / (1.0 + K) * Tf / sh->g_f;
  const double w_r = w0 * (u_lock / ub - 1.0) / K;
  const double pb = -t_b * w_r;
  ok = ok && (ub <= u_lock + 1e-12 || Tf >= -1e-9);
  double ps = 0.0;
  double wmin = INFINITY;
  for (int i = 0; i < 4; i++) {
    ps += F[i] * (q[i] * r_w[i] - 1.0);
    const double wm = r_z[i] > 0.01 ? 1.0 - fabs(F[i]) / (mu[i] * r_z[i]) : 0.0;
    wmin = hm_min(wmin, wm);
  }
  out->ok = ok;
  out->wmin = wmin;
  out->eta = ok ? 1.0 / (w0 * sh->ras) : 0.0;
  out->p_slip = ps;
  out->p_brake = hm_max(pb, 0.0);
  out->Tf = Tf;
}

// Newton's first guess of candidate b's front axle torque from the roots of the two before it
double hm_qs_guess(const double* u, int b, double x1, double x2) {
  if (b < 2 || u[b - 1] == u[b - 2]) return x1;
  return x1 + (x1 - x2) * (u[b] - u[b - 1]) / (u[b - 1] - u[b - 2]);
}

void hm_qs_heptu_batch(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                       double f_total, int n, const double* u, double u_fd, double K, double u_lock,
                       int iterations, int* feasible, double* min_wmi, double* eta, double* p_slip,
                       double* p_brake) {
  hm_qs_shared sh;
  hm_qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock, &sh);
  double x1 = f_total / (sh.a_f + sh.a_r), x2 = x1;
  hm_qs_cand c;
  for (int b = 0; b < n; b++) {
    hm_qs_candidate(r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations, &sh, hm_qs_guess(u, b, x1, x2),
                    &c);
    feasible[b] = c.ok, min_wmi[b] = c.wmin, eta[b] = c.eta, p_slip[b] = c.p_slip, p_brake[b] = c.p_brake;
    x2 = x1, x1 = c.Tf;
  }
}

// candidate b into the running choice (quasistatic.choice_step; ties and NaN as numpy's argmax)
void hm_choice_step(int b, int ok, double wmin, double eta, double ps, double pb, int power, double brake_weight,
                    double margin, hm_choice* c) {
  if (!ok) return;
  c->any_feas = 1;
  if (c->i_wmi < 0 || (!isnan(c->best_wmi) && (wmin > c->best_wmi || isnan(wmin)))) {
    c->i_wmi = b;
    c->best_wmi = wmin;
  }
  if (wmin >= margin) {
    const double v = power ? ps + brake_weight * pb : eta;
    if (c->i_ok < 0 || (!isnan(c->best) && (isnan(v) || (power ? v < c->best : v > c->best)))) {
      c->i_ok = b;
      c->best = v;
    }
  }
}

void hm_choice_init(hm_choice* c) {
  c->any_feas = 0, c->i_wmi = -1, c->i_ok = -1;
  c->best_wmi = 0.0, c->best = 0.0;
}

double hm_choice_of(const double* u, const hm_choice* c) {
  if (!c->any_feas) return 1.0;
  if (c->i_ok < 0) return u[c->i_wmi];
  return u[c->i_ok];
}

double hm_choose_among(int n, const double* u, const int* feasible, const double* min_wmi, const double* eta,
                       const double* p_slip, const double* p_brake, int power, double brake_weight,
                       double margin) {
  hm_choice c;
  hm_choice_init(&c);
  for (int b = 0; b < n; b++)
    hm_choice_step(b, feasible[b], min_wmi[b], eta[b], p_slip[b], p_brake[b], power, brake_weight, margin, &c);
  return hm_choice_of(u, &c);
}

double hm_qs_choose(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                    double f_total, int n, const double* u, double u_fd, double K, double u_lock, int iterations,
                    int power, double brake_weight, double margin) {
  hm_qs_shared sh;
  hm_qs_setup(r_z, mu, k, r_w, u_fd, K, u_lock, &sh);
  hm_choice ch;
  hm_choice_init(&ch);
  double x1 = f_total / (sh.a_f + sh.a_r), x2 = x1;
  hm_qs_cand c;
  for (int b = 0; b < n; b++) {
    hm_qs_candidate(r_z, mu, k, r_w, f_total, u[b], u_fd, K, u_lock, iterations, &sh, hm_qs_guess(u, b, x1, x2),
                    &c);
    x2 = x1, x1 = c.Tf;
    hm_choice_step(b, c.ok, c.wmin, c.eta, c.p_slip, c.p_brake, power, brake_weight, margin, &ch);
  }
  return hm_choice_of(u, &ch);
}

// ---------------------------------------------------------------- the adaptive controller's estimator
// One EKF/RLS step per wheel on Eq. 15, in place on the estimates th (mu, k of each wheel) and
// their covariances cov (2x2 each, raveled), as controllers/adaptive.py's estimate_step
void hm_ka_estimate(double th[8], double cov[16], const double slip[4], const double f_x[4], const double r_z[4],
                    double lam, double s_min, double noise2) {
  for (int n = 0; n < 4; n++) {
    const double s = slip[n];
    const double rz = r_z[n];
    const double mu = th[2 * n];
    const double k = th[2 * n + 1];
    const double a = fabs(s);
    const double e = exp(-k * a);
    const double sg = !isnan(s) ? hm_sign(s) : s;
    const double pred = mu * rz * sg * (1 - e);
    const double h0 = rz * sg * (1 - e);
    const double h1 = mu * rz * a * e * sg;
    if (!(a >= s_min && rz > 500.0)) continue;
    const int c = 4 * n;
    const double p00 = cov[c] / lam, p01 = cov[c + 1] / lam, p10 = cov[c + 2] / lam, p11 = cov[c + 3] / lam;
    const double ph0 = p00 * h0 + p01 * h1;
    const double ph1 = p10 * h0 + p11 * h1;
    const double sv = h0 * ph0 + h1 * ph1 + noise2;
    const double g0 = ph0 / sv;
    const double g1 = ph1 / sv;
    const double err = f_x[n] - pred;
    th[2 * n] = hm_min(hm_max(mu + g0 * err, 0.05), 1.5);
    th[2 * n + 1] = hm_min(hm_max(k + g1 * err, 1.0), 60.0);
    cov[c] = p00 - g0 * ph0, cov[c + 1] = p01 - g0 * ph1;
    cov[c + 2] = p10 - g1 * ph0, cov[c + 3] = p11 - g1 * ph1;
  }
}

// ---------------------------------------------------------------- the torque-vectoring rear axle
// SlipYawVectoring's law, clipped to [0, cap] as Simulation._apply_vectoring clips it
void hm_tv_law(double omega_rl, double omega_rr, double v_x, double steer, double yaw_rate, double k_slip,
               double band, double k_yaw, double cap, double wheelbase, double out[2]) {
  const double dw = omega_rl - omega_rr;
  double t_l = k_slip * hm_max(0.0, -dw - band);
  double t_r = k_slip * hm_max(0.0, dw - band);
  if (fabs(v_x) > 1.0) {
    const double e = v_x * tan(steer) / wheelbase - yaw_rate;
    if (e > 0)
      t_r += k_yaw * e;
    else
      t_l -= k_yaw * e;
  }
  out[0] = hm_min(hm_max(hm_min(t_l, cap), 0.0), cap);
  out[1] = hm_min(hm_max(hm_min(t_r, cap), 0.0), cap);
}

// ---------------------------------------------------------------- the control instant
// A control instant on plain structs: from the state st into next (they may be the same).
// Returns the commanded u (next->u_cmd), or NAN with next left as st where the candidates
// are more than HM_MAX_CAND.
double hm_ctrl_instant(const hm_ctrl_params* p, const hm_grid* grid, const hm_ctrl_input* in,
                       const hm_ctrl_state* st, hm_ctrl_state* next) {
  if (next != st) memcpy(next, st, sizeof(hm_ctrl_state));
  const int n = (int)p->n_cand;
  if (!(p->n_cand >= 0.0 && n <= HM_MAX_CAND)) return NAN;
  const double kc = p->kind;
  if (kc == HM_KCTRL_ADAPTIVE)
    hm_ka_estimate(next->theta, next->cov, in->slip, in->f_x, in->r_z, p->ka_lam, p->ka_smin, p->ka_noise2);
  double w_rz[4], w_mu[4], w_k[4], smp[6];
  for (int i = 0; i < 4; i++) {
    if (kc == HM_KCTRL_OPTIMIZED && p->soil != 0.0) {
      // on soil the oracle is the law at the wheel: peak thrust over R_z and its slope
      w_mu[i] = in->mu[i] > 0.0 ? in->mu[i] : 0.5;
      w_k[i] = in->k[i] > 0.0 ? in->k[i] : 1.0;
    } else if (kc == HM_KCTRL_OPTIMIZED) {
      hm_sample_point(grid->maps, in->wpos[3 * i], in->wpos[3 * i + 1], grid->x0, grid->dx, grid->nx, grid->y0,
                      grid->dy, grid->ny, smp);
      w_mu[i] = smp[3], w_k[i] = smp[4];
    } else {
      w_mu[i] = next->theta[2 * i], w_k[i] = next->theta[2 * i + 1];
    }
    const double rz = in->r_z[i];
    w_rz[i] = (rz >= 1.0 || isnan(rz)) ? rz : 1.0;
  }
  const double f = in->f_demand;
  const double a = hm_min(1.0, p->ctrl_dt / p->qs_tau);
  next->demand = next->demand_set == 0.0 ? f : next->demand + a * (f - next->demand);
  next->demand_set = 1.0;
  double rz_sum = 0.0;
  for (int i = 0; i < 4; i++) rz_sum += in->r_z[i];
  double u;
  if (rz_sum <= 0) {
    u = 1.0;
  } else {
    u = hm_qs_choose(w_rz, w_mu, w_k, p->r_w, next->demand, n, p->u, p->u_fd, p->K, p->u_lock,
                     (int)p->qs_iter, p->qs_power != 0.0, p->qs_bw, p->qs_margin);
    next->u_last = u;
  }
  next->u_cmd = hm_min(hm_max(u, p->u_lock), p->u_max);
  return next->u_cmd;
}
