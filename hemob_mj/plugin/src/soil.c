// The Bekker–Wong tire–terrain law (docs/soils.md), a wheel at a time: the normal direction
// (tire and soil in series, slip sinkage, the rut's floor, the elastic tire's cap), the
// ground's changes along x (the descent ramp), the front wheels' ruts, and the shear
// (Janosi–Hanamoto over the contact length). Op for op as hemob_mj/physics/soil_law.py
// (rigid_load, compaction, elastic_sinkage, slip_sinkage_factor, jh_shape, contact_length,
// contact, descent_slope, ramp, rut_write, rut_cell, rut_read, soil_contact, soil_shear) and the
// soil stage's oracle tests/soil_stage_oracle.py (soil_row, soil_tire, travel, hard_ground).
#include <math.h>

#include "hemob.h"
#include "laws.h"

// the plugin's lengths are the Python law's constants (a test holds them to soil_law.py)
_Static_assert(sizeof(((hm_params*)0)->soil_tab) == 6 * HM_MAX_SOILS * sizeof(double), "soil_tab");
_Static_assert(sizeof(((hm_params*)0)->soil_seg) == 4 * HM_MAX_SOIL_SEGMENTS * sizeof(double), "soil_seg");
_Static_assert(sizeof(((hm_params*)0)->soil_pat) == HM_MAX_SOIL_SEGMENTS * sizeof(double), "soil_pat");
_Static_assert(sizeof(((hm_state*)0)->rut) == 2 * HM_NRUT * HM_RUT_FIELDS * sizeof(double), "rut");

// Python's x % m for floats (the result takes the divisor's sign)
static double pymod(double x, double m) {
  double r = fmod(x, m);
  if (r != 0.0 && ((r < 0.0) != (m < 0.0))) r += m;
  return r;
}

// ---------------------------------------------------------------- closed forms
double hm_rigid_load(double z, double n, double k, double b, double d) {
  if (z <= 0.0) return 0.0;
  return (3.0 - n) / 3.0 * b * k * sqrt(d) * pow(z, (2.0 * n + 1.0) / 2.0);
}

double hm_compaction(double z_from, double z_to, double n, double k, double b) {
  if (z_to <= z_from) return 0.0;
  return b * k * (pow(z_to, n + 1.0) - pow(z_from, n + 1.0)) / (n + 1.0);
}

double hm_elastic_sinkage(double p_t, double n, double k) { return pow(p_t / k, 1.0 / n); }

double hm_slip_sinkage_factor(double s) {
  const double i = hm_min(fabs(s), 1.0);
  return (1.0 + i) / (1.0 - 0.5 * i);
}

void hm_jh_shape(double x, double out[2]) {
  if (x < 0.5) {
    double t = 0.5 * x, u = 0.5;
    double h = t, dh = u;
    for (int j = 1; j < 24; j++) {
      t *= -x / (double)(j + 2);
      u *= -x * (double)(j + 1) / (double)(j * (j + 2));
      h += t;
      dh += u;
    }
    out[0] = h;
    out[1] = dh;
    return;
  }
  const double e = exp(-x);
  out[0] = 1.0 + expm1(-x) / x;
  out[1] = (1.0 - e * (1.0 + x)) / (x * x);
}

double hm_contact_length(double z, double r, double w, double b, double p_t) {
  const double arc = z > 0.0 ? r * acos(hm_max(1.0 - z / r, -1.0)) : 0.0;
  const double flat = w > 0.0 ? w / (b * p_t) : 0.0;
  return hm_max(arc, flat);
}

// ---------------------------------------------------------------- the normal direction
void hm_contact(double d0, double rate, double k_t, double c_t, double z_rut, double f_s, double n,
                double k, double b, double d, double p_t, double out[2]) {
  double lo = z_rut;
  if (d0 <= lo) { out[0] = 0.0; out[1] = lo; return; }          // off the ground (or above the rut's floor)
  const double f_lo = k_t * (d0 - lo) + c_t * rate;
  if (f_lo <= 0.0) { out[0] = 0.0; out[1] = lo; return; }       // leaving the ground: it does not pull
  if (f_lo <= hm_rigid_load(lo / f_s, n, k, b, d)) { out[0] = f_lo; out[1] = lo; return; }   // the floor holds
  double hi = hm_max(lo, f_s * hm_elastic_sinkage(p_t, n, k));
  const double f_hi = k_t * (d0 - hi) + c_t * rate;
  if (f_hi >= hm_rigid_load(hi / f_s, n, k, b, d)) { out[0] = hm_max(f_hi, 0.0); out[1] = hi; return; }
  // the root of g(z) = tire(z) - soil(z), decreasing: safeguarded Newton in a bracket
  hi = hm_min(hi, d0 + c_t * rate / k_t);
  const double e = 0.5 * (n + 0.5);
  double z = 0.5 * (lo + hi);
  for (int it = 0; it < 100; it++) {
    const double ws = hm_rigid_load(z / f_s, n, k, b, d);
    const double g = k_t * (d0 - z) + c_t * rate - ws;
    if (g > 0.0) lo = z;
    else hi = z;
    const double dg = -k_t - (z > 0.0 ? e * ws / z : 0.0);
    double zn = z - g / dg;
    if (!(lo < zn && zn < hi)) zn = 0.5 * (lo + hi);
    const int done = fabs(zn - z) <= 1e-15 * z || hi - lo <= 1e-15 * hi;
    z = zn;
    if (done) break;
  }
  out[0] = hm_max(k_t * (d0 - z) + c_t * rate, 0.0);
  out[1] = z;
}

void hm_soil_contact(double s, double d0, double rate, double z_rut, const double soil[6], double b, double r,
                     double p_t, double k_t, double c_t, double out[2]) {
  const double k = soil[1] / b + soil[2];
  hm_contact(d0, rate, k_t, c_t, z_rut, hm_slip_sinkage_factor(s), soil[0], k, b, 2.0 * r, p_t, out);
}

// ---------------------------------------------------------------- the ground's changes along x
double hm_descent_slope(double w, double z, double r, double b, double p_t) {
  const double l = hm_contact_length(z, r, w, b, p_t);
  return l > 0.0 ? z / l : 0.0;
}

void hm_ramp(double w, double z, double d0, double rate, double k_t, double c_t, double zeta, double dz,
             double out[2]) {
  if (z <= zeta + dz) { out[0] = w; out[1] = z; return; }
  z = zeta + dz;
  if (w <= 0.0 && d0 <= z) { out[0] = 0.0; out[1] = z; return; }
  out[0] = hm_max(k_t * (d0 - z) + c_t * rate, 0.0);
  out[1] = z;
}

// ---------------------------------------------------------------- the ruts
void hm_rut_write(double* rut, int track, double x, double y, double z, double dx) {
  const double cell = floor(x / dx);
  const long at = (track * HM_NRUT + (long)pymod(cell, HM_NRUT)) * HM_RUT_FIELDS;
  rut[at] = z;
  rut[at + 1] = cell;
  rut[at + 2] = y;
}

double hm_rut_cell(const double* rut, int track, double cell, double y, double half_width) {
  const long at = (track * HM_NRUT + (long)pymod(cell, HM_NRUT)) * HM_RUT_FIELDS;
  if (rut[at + 1] == cell && fabs(rut[at + 2] - y) <= half_width && rut[at] > 0.0) return rut[at];
  return 0.0;
}

double hm_rut_read(const double* rut, int track, double x, double y, double dx, double half_width) {
  const double u = x / dx - 0.5;
  const double cell = floor(u);
  const double f = u - cell;
  const double z0 = hm_rut_cell(rut, track, cell, y, half_width);
  const double z1 = hm_rut_cell(rut, track, cell + 1.0, y, half_width);
  return z0 + f * (z1 - z0);
}

// ---------------------------------------------------------------- the shear
void hm_soil_shear(double s, double tan_a, double omega, double r_w, double v_x, double v_y, double w, double z,
                   double z_rut, const double soil[6], double b, double r, double p_t, double sigma, double v_eps,
                   double zeta, double j_spin, double m_corner, double dt, double out[10]) {
  const double n = soil[0], k_c = soil[1], k_phi = soil[2], c = soil[3], phi = soil[4], kj = soil[5];
  const double k = k_c / b + k_phi;
  const double r_c = w > 0.0 ? hm_compaction(z_rut, z, n, k, b) : 0.0;
  const double l = w > 0.0 ? hm_contact_length(z, r, w, b, p_t) : 0.0;
  const double f_peak = w > 0.0 ? b * l * c + w * tan(phi) : 0.0;
  // longitudinal relaxed slip, implicit Euler (hm_wheel_step's)
  const double v_t = omega * r_w;
  const double g = dt / sigma;
  const double v_ref = hypot(hm_max(fabs(v_t), fabs(v_x)), v_eps);
  const double s_new = (s + g * (v_t - v_x)) / (1.0 + g * v_ref);
  const double lk = l / kj;
  double jh[2];
  hm_jh_shape(fabs(s_new) * lk, jh);
  const double c_x = f_peak * lk * jh[1];                               // dF_x/ds
  const double d_x = 2.0 * zeta * sqrt(c_x * sigma * j_spin) / r_w;
  double f_x = f_peak * hm_sign(s_new) * jh[0] + d_x * (s_new - s) / dt;
  f_x = hm_min(hm_max(f_x, -f_peak), f_peak);
  // lateral relaxed tan(alpha), implicit Euler; Janosi–Hanamoto in the lateral shear
  const double a_new = (tan_a + g * v_y) / (1.0 + g * hypot(v_x, v_eps));
  hm_jh_shape(fabs(a_new) * lk, jh);
  const double c_y = f_peak * lk * jh[1];
  const double d_y = 2.0 * zeta * sqrt(c_y * sigma * m_corner);
  double f_y = -(f_peak * hm_sign(a_new) * jh[0] + d_y * (a_new - tan_a) / dt);
  const double room = sqrt(hm_max(f_peak * f_peak - f_x * f_x, 0.0));
  f_y = hm_min(hm_max(f_y, -room), room);
  // compaction resistance, opposing travel
  const double r_x = -r_c * v_x / sqrt(v_x * v_x + V_ROLL_REG * V_ROLL_REG);
  out[0] = s_new;
  out[1] = a_new;
  out[2] = f_x;
  out[3] = f_y;
  out[4] = r_x;
  out[5] = w;
  out[6] = z;
  out[7] = r_c;
  out[8] = w > 0.0 ? f_peak / w : 0.0;
  out[9] = 0.5 * lk;
}

// ---------------------------------------------------------------- the vehicle's soil stage
int hm_soil_row(const hm_params* P, const double* maps, double x, double y) {
  if (P->soil_map[0] != 0.0) {
    const int nx = (int)P->map_nx[0];
    const int i = (int)hm_min(hm_max((x - P->map_x0[0]) / P->map_dx[0] + 0.5, 0.0), nx - 1.0);
    const int j = (int)hm_min(hm_max((y - P->map_y0[0]) / P->map_dy[0] + 0.5, 0.0), P->map_ny[0] - 1.0);
    const double k = maps[4 * (long)nx * (long)P->map_ny[0] + (long)j * nx + i];
    if (k >= 0.0) return (int)P->soil_pat[(int)k];
  }
  int row = (int)P->soil_course[0];
  for (int j = 0; j < (int)P->soil_nseg[0]; j++) {
    const double* seg = P->soil_seg + 4 * j;
    const double side = seg[2];
    if (seg[0] <= x && x < seg[1] && (side == 0.0 || (side == 1.0) == (y >= 0.0))) row = (int)seg[3];
  }
  return row;
}

double hm_travel(double v_x, double omega, double r_w, double dt) {
  return hm_max(fabs(v_x), fabs(omega * r_w)) * dt;
}

double hm_hard_ground(const hm_state* st, hm_state* next, int i, double v_x, double omega, double r_w, double dt) {
  const double g = hm_max(st->zground[i] - hm_travel(v_x, omega, r_w, dt) * st->zslope[i], 0.0);
  next->zground[i] = g;
  return g;
}

void hm_soil_tire(const hm_params* P, const hm_state* st, hm_state* next, int i, int row, double px, double py,
                  double defl, double rate, double omega, double r_w, double v_x, double v_y, double dt,
                  hm_soil_wheel* out) {
  const int track = i % 2;   // FL, RL: the left track; FR, RR: the right
  const double b = P->tire_b[0], r = P->tire_r[0], p_t = P->tire_p[0], k_t = P->tire_k[0], c_t = P->tire_c[0];
  // a rear wheel reads the rut its front wheel wrote this step (next's ruts)
  const double z_rut = i >= 2 ? hm_rut_read(next->rut, track, px, py, P->rut_dx[0], HM_RUT_Y_HALF * b) : 0.0;
  const double* soil = P->soil_tab + 6 * row;
  double wz[2], sh[10];
  hm_soil_contact(st->slip[i], defl, rate, z_rut, soil, b, r, p_t, k_t, c_t, wz);
  const double slope = hm_descent_slope(wz[0], wz[1], r, b, p_t);
  const double dz = hm_travel(v_x, omega, r_w, dt) * hm_max(slope, st->zslope[i]);
  hm_ramp(wz[0], wz[1], defl, rate, k_t, c_t, st->zground[i], dz, wz);
  next->zground[i] = wz[1];
  if (slope > 0.0) next->zslope[i] = slope;
  hm_soil_shear(st->slip[i], st->tan_a[i], omega, r_w, v_x, v_y, wz[0], wz[1], z_rut, soil, b, r, p_t,
                P->sigma[0], P->v_eps[0], P->zeta[0], P->j_spin[0], P->m_corner[0], dt, sh);
  const double r_z = sh[5], z = sh[6], r_c = sh[7];
  if (i < 2 && r_z > 0.0) hm_rut_write(next->rut, track, px, py, z, P->rut_dx[0]);
  out->s = sh[0];
  out->tan_a = sh[1];
  out->f_x = sh[2];
  out->f_y = sh[3];
  out->r_x = sh[4];
  out->r_z = r_z;
  out->mu = sh[8];
  out->k = sh[9];
  out->f_r = r_z > 0.0 ? r_c / r_z : 0.0;
  out->sinkage = hm_max(z - z_rut, 0.0);
  out->r_c = r_c;
}
