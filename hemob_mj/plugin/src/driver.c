// hemob's built-in driver (docs/reference/model.md, the speed protocol), op for op as
// hemob_mj/physics/driver.py (target_speed, driver_command, force_demand), the lane keeping's
// Stanley law hemob_mj/controllers/lane_keeping.py (path_steer) and the route queries
// hemob_mj/physics/route.py (project, planned_speed). A path is a route table: n rows of
// x, y, s (arc length), heading, curvature, planned speed (row-major, 6 columns).
#include <math.h>

#include "hemob.h"
#include "laws.h"

#define C_X 0
#define C_Y 1
#define C_S 2
#define C_H 3
#define C_K 4
#define C_V 5
#define AT(path, i, c) ((path)[6 * (i) + (c)])

// V*(t): from v0 to speed over the ramp time
double hm_target_speed(double t, double speed, double ramp, double v0) {
  return v0 + (speed - v0) * hm_min(1.0, t / ramp);
}

// out = (omega_0*, a_desired): omega_0* = V*/r_a*^0 (Eq. 21); with asks the acceleration of V*
// over the last control period (0 at the first instant, v_star_prev NaN), else NaN
void hm_driver_command(double v_star, double v_star_prev, int asks, double r_a_star0, double ctrl_dt,
                       double out[2]) {
  double a_des = NAN;
  if (asks) a_des = isnan(v_star_prev) ? 0.0 : (v_star - v_star_prev) / ctrl_dt;
  out[0] = v_star / r_a_star0;
  out[1] = a_des;
}

// Eq. 1's force demand: sum F_x less m*a_actual plus m*a_desired (NaN: the acceleration that happened)
double hm_force_demand(const double f_x[4], double mass, double a_desired, double v_x, double v_x_prev,
                       double ctrl_dt) {
  const double a_act = isnan(v_x_prev) ? 0.0 : (v_x - v_x_prev) / ctrl_dt;
  const double a_des = isnan(a_desired) ? a_act : a_desired;
  double f_sum = 0.0;
  for (int i = 0; i < 4; i++) f_sum += f_x[i];
  return f_sum + mass * (a_des - a_act);
}

static double param(const double* path, int i, double px, double py) {
  const double ax = AT(path, i, C_X), ay = AT(path, i, C_Y);
  const double dx = AT(path, i + 1, C_X) - ax, dy = AT(path, i + 1, C_Y) - ay;
  return ((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy);
}

// the projection of (px, py) on the path, walking from segment i0: out = (segment, s, e,
// heading, curvature), e left of the path +; the first and last segments extend as lines
void hm_project(const double* path, int n, int i0, double px, double py, double out[5]) {
  const int nseg = n - 1;
  int i = i0 > 0 ? i0 : 0;
  if (nseg - 1 < i) i = nseg - 1;
  int moved = 0;
  while (i < nseg - 1 && param(path, i, px, py) > 1.0) {
    i += 1;
    moved = 1;
  }
  if (!moved)
    while (i > 0 && param(path, i, px, py) < 0.0) i -= 1;
  const double ax = AT(path, i, C_X), ay = AT(path, i, C_Y);
  const double dx = AT(path, i + 1, C_X) - ax, dy = AT(path, i + 1, C_Y) - ay;
  const double ln = sqrt(dx * dx + dy * dy);
  const double ux = dx / ln, uy = dy / ln;
  double t = ((px - ax) * ux + (py - ay) * uy) / ln;
  if (i > 0) t = hm_max(t, 0.0);
  if (i < nseg - 1) t = hm_min(t, 1.0);
  out[0] = i;
  out[2] = (py - ay) * ux - (px - ax) * uy;
  out[1] = AT(path, i, C_S) + t * (AT(path, i + 1, C_S) - AT(path, i, C_S));
  out[3] = AT(path, i, C_H) + t * (AT(path, i + 1, C_H) - AT(path, i, C_H));
  out[4] = AT(path, i, C_K) + t * (AT(path, i + 1, C_K) - AT(path, i, C_K));
}

// the planned speed at arc length s, the segment searched from i0
double hm_planned_speed(const double* path, int n, int i0, double s) {
  int i = i0 > 0 ? i0 : 0;
  if (n - 2 < i) i = n - 2;
  while (i < n - 2 && AT(path, i + 1, C_S) < s) i += 1;
  while (i > 0 && AT(path, i, C_S) > s) i -= 1;
  const double s0 = AT(path, i, C_S), s1 = AT(path, i + 1, C_S);
  const double t = hm_min(hm_max((s - s0) / (s1 - s0), 0.0), 1.0);
  return AT(path, i, C_V) + t * (AT(path, i + 1, C_V) - AT(path, i, C_V));
}

// the Stanley law with yaw-rate damping on the path: the steer angle (rad), clipped to
// +-max_angle; state[0] the path segment of the last projection (updated)
double hm_path_steer(const double* path, int n, double* state, double x, double y, double yaw, double v_x,
                     double yaw_rate, double lead_a, double max_angle, double k_e, double k_r,
                     double v_soft) {
  const int fwd = v_x >= -0.05;
  const double lead = fwd ? lead_a : -lead_a;
  const double px = x + lead * cos(yaw);
  const double py = y + lead * sin(yaw);
  double pr[5];
  hm_project(path, n, (int)state[0], px, py, pr);
  state[0] = pr[0];
  const double e = pr[2], h = pr[3], kappa = pr[4];
  double psi = yaw - h;
  psi = atan2(sin(psi), cos(psi));
  const double d = psi + atan(k_e * e / (fabs(v_x) + v_soft));
  double delta;
  if (kappa != 0.0)
    delta = fwd ? -d - k_r * (yaw_rate - v_x * kappa) : d;
  else
    delta = fwd ? -d - k_r * yaw_rate : d;
  return hm_max(-max_angle, hm_min(max_angle, delta));
}
