// The mobility indices of one state (docs/reference/model.md, mobility indices), op for op as
// hemob_mj/physics/indices.py (state_indices), and the measured u_HE-PTU:
// WMI (Eq. 18), VMI (19), K_a (9, 15), r_a^0 (11), r_a*^0 (21), m_H (8), V_a (4), V_a* (22),
// s_delta_a (2), eta_vmp (23).
#include <math.h>

#include "hemob.h"

#define RZ_MIN_FRACTION 0.01   // a wheel below 1 % of its static load has no traction margin

void hm_state_indices(const double f_x[4], const double mu_px[4], const double r_z[4], const double k[4],
                      const double r_w0[4], double r_z_static, double omega0, double v_x, double u_hept,
                      double u_fd, hm_indices* out) {
  const double rz_min = RZ_MIN_FRACTION * r_z_static;
  double wsum = 0.0;
  for (int i = 0; i < 4; i++) {
    const double w = r_z[i] > rz_min ? 1.0 - fabs(f_x[i]) / (mu_px[i] * r_z[i]) : 0.0;
    out->wmi[i] = w;
    wsum += w;
  }
  double K1 = mu_px[0] * r_z[0] * k[0] + mu_px[1] * r_z[1] * k[1];
  double K2 = mu_px[2] * r_z[2] * k[2] + mu_px[3] * r_z[3] * k[3];
  if (!(K1 + K2 > 0)) {     // airborne: equal weights
    K1 = 1.0;
    K2 = 1.0;
  }
  const double r1 = 0.5 * (r_w0[0] + r_w0[1]), r2 = 0.5 * (r_w0[2] + r_w0[3]);
  const double u1 = u_hept * u_fd, u2 = u_fd;
  const double ra0 = (K1 * r1 / u1 + K2 * r2 / u2) / (K1 + K2);             // Eq. 11
  const double ras = (K1 * r1 + K2 * r2) / (u_fd * (K1 + K2));               // Eq. 21
  const double v_a = omega0 * ra0, v_as = omega0 * ras;                      // Eqs. 4, 22
  out->vmi = wsum / 4.0;
  out->k_a[0] = K1;
  out->k_a[1] = K2;
  out->r_a0 = ra0;
  out->r_a_star0 = ras;
  out->m_h[0] = 1 - ra0 * u1 / r1;                                           // Eq. 8
  out->m_h[1] = 1 - ra0 * u2 / r2;
  out->v_a = v_a;
  out->v_a_star = v_as;
  out->s_delta_a = fabs(v_a) > 1e-9 ? (v_a - v_x) / v_a : 0.0;             // Eq. 2
  out->eta_vmp = fabs(v_as) > 1e-9 ? v_x / v_as : 0.0;                     // Eq. 23
}

// the measured u_HE-PTU: omega_0/(omega_front_axle*u_fd); near standstill the planetary's
// kinematics u_lock*omega_0/(omega_0 + K*omega_r), else the slewed command
double hm_u_measured(double omega0, double omega_fl, double omega_fr, double omega_ring, double u_fd,
                     double K, double u_lock, double u_ref) {
  const double wfa = 0.5 * (omega_fl + omega_fr);
  if (fabs(wfa) > 0.5) return omega0 / (wfa * u_fd);
  const double den = omega0 + K * omega_ring;
  if (fabs(omega0) > 0.5 && fabs(den) > 1e-9) return u_lock * omega0 / den;
  return u_ref;
}
