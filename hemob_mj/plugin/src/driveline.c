// The driveline's control hardware (docs/reference/model.md, driveline): the power unit's
// limits, its power mode and speed governor, and the HE-PTU ring brake with its ring-speed
// servo. Op for op as hemob_mj/physics/driveline.py. The mechanics (shafts, gear sets) are
// MuJoCo's: hinge joints and fixed tendons held by equalities in the MJCF.
#include <math.h>

#include "hemob.h"
#include "laws.h"

// |T| <= T_max and |T*omega_0| <= P_max
double hm_torque_limit(double torque, double omega0, double torque_max, double power_max) {
  double tmax = torque_max;
  if (fabs(omega0) > 1e-6) tmax = hm_min(tmax, power_max / fabs(omega0));
  return hm_max(-tmax, hm_min(tmax, torque));
}

// power mode: T = P*/max(|omega_0|, omega_min) within the limits
double hm_power_torque(double power_cmd, double omega0, double torque_max, double power_max) {
  const double w = hm_max(fabs(omega0), HM_OMEGA_MIN);
  return hm_torque_limit(power_cmd / w, omega0, torque_max, power_max);
}

// a torque additionally limited to |T*omega_0| <= power
double hm_power_capped(double torque, double power, double omega0) {
  const double cap = power / hm_max(fabs(omega0), HM_OMEGA_MIN);
  return hm_max(-cap, hm_min(cap, torque));
}

// PI speed governor, conditional-integration anti-windup: out = (integral', torque)
void hm_governor_step(double integral, double omega0_cmd, double omega0, double dt, double kp,
                      double ki, double torque_max, double power_max, double out[2]) {
  const double e = omega0_cmd - omega0;
  const double raw = kp * e + ki * (integral + e * dt);
  const double t = hm_torque_limit(raw, omega0, torque_max, power_max);
  if (t == raw || (raw > t && e < 0) || (raw < t && e > 0)) integral += e * dt;
  out[0] = integral;
  out[1] = hm_torque_limit(kp * e + ki * integral, omega0, torque_max, power_max);
}

// ring speed that gives the ratio u: omega_r = omega_0*(u_lock/u - 1)/K
double hm_ring_speed_for(double u, double omega0, double K, double u_lock) {
  return omega0 * (u_lock / u - 1.0) / K;
}

// normalized eddy-current brake torque (Kloss form), x = omega/omega_c
double hm_kloss(double x) { return 2.0 * x / (1.0 + x * x); }

// one step of the ring-speed servo and the brake
void hm_brake_step(double integral, double field, double u_cmd, double omega0, double omega_ring,
                   double dt, double K, double u_lock, double kp, double ki, double capacity,
                   int eddy, double omega_c, double tau, hm_brake* out) {
  const double target = hm_ring_speed_for(u_cmd, omega0, K, u_lock);
  const double direction = omega0 >= 0 ? 1.0 : -1.0;
  // positive error: the ring turns backwards faster than wanted -> more brake
  const double e = (target - omega_ring) * direction;
  const double raw = kp * e + ki * (integral + e * dt);
  const double t = hm_min(hm_max(raw, 0.0), capacity);
  if (t == raw || (raw > t && e < 0) || (raw < t && e > 0)) integral += e * dt;
  const double t_cmd = hm_min(hm_max(kp * e + ki * integral, 0.0), capacity);
  out->integral = integral;
  out->target = target;
  out->t_cmd = t_cmd;
  if (!eddy) {
    out->field = field;
    out->frictionloss = t_cmd;
    out->torque = 0.0;
    return;
  }
  // eddy: the field that gives t_cmd at the target ring speed, then the field's lag; the
  // torque opposes omega_r (kloss is odd)
  const double x_t = hm_max(fabs(target), 0.05 * omega_c) / omega_c;
  const double f_cmd = hm_min(1.0, t_cmd / (capacity * hm_kloss(x_t)));
  field += (f_cmd - field) * hm_min(1.0, dt / tau);
  out->field = field;
  out->frictionloss = 0.0;
  out->torque = -capacity * field * hm_kloss(omega_ring / omega_c);
}

// the friction torque limit between a differential's outputs from its input torque:
// Torsen (TBR-1)/(TBR+1)*|T_in| (so that T_high <= TBR*T_low), clutch-pack T_pre + c*|T_in|;
// open and locked: 0
double hm_diff_friction(int code, double t_in, double bias, double preload, double ramp) {
  if (code == HM_DIFF_TORSEN) return (bias - 1.0) / (bias + 1.0) * fabs(t_in);
  if (code == HM_DIFF_CLUTCH) return preload + ramp * fabs(t_in);
  return 0.0;
}
