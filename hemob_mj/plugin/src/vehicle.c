// The plugin "hemob.vehicle": registration, state, and the stages of a physics step.
//
// MJCF (written by hemob_mj.plugin.scene):
//   <extension><plugin plugin="hemob.vehicle"><instance name="vehicle"/></plugin></extension>
//   <custom><numeric name="hemob_params" .../><numeric name="hemob_maps" .../></custom>
//   <actuator><plugin name="throttle" joint="input" instance="vehicle" .../>   (drive 0)
//             or <plugin name="speed" joint="input" instance="vehicle" .../>   (drive 1: the driver)
//             or power (drive 2: the power protocol), or torque (drive 3: the torque protocol)
//             <plugin name="v_star" joint="input" gear="0" instance="vehicle" .../>   (drive 1 or 2,
//             optional: V*(t) itself, m/s, the caller's at each control instant, in the stead of
//             the driver's ramp: hemob's V*(t) profile; its force is zero)
//             <plugin name="tv_left" joint="input" gear="0" instance="vehicle" .../>, and tv_right
//             (the torque-vectoring rear axle, optional, both or none: its clutch torques, N*m,
//             the caller's at each control instant, clipped to [0, tv_cap], in the stead of the
//             slip-yaw law hm_tv_law: a vectoring controller of hemob's user; no force)
//             <plugin name="u_hept" joint="ring" instance="vehicle" .../></actuator>   (HE-PTU;
//             with a built-in u controller, kctrl 1 or 2, its control is ignored: the
//             controller's command drives the ring servo, the actuator carries the brake's torque)
//   <custom><numeric name="hemob_route" .../></custom>   (route 1: the driver's path)
//   <sensor><plugin name="hemob" instance="vehicle"/></sensor>
//
// A step (mj_step), in MuJoCo's order:
//   PASSIVE   (mj_fwdVelocity)   stage_instant: at a control instant of the speed, power or
//                                torque drive (the step count a multiple of ctrl_steps) the
//                                driver and lane keeping (driver.c) from the step before's
//                                measurements, then the built-in HE-PTU controller (kctrl:
//                                the optimized or adaptive one, controllers.c) and the torque-
//                                vectoring clutches' law (hm_tv_law, or the tv_left and
//                                tv_right actuators' commands, clipped) on the same
//                                measurements and the driver's fresh force demand;
//                                stage_tires: each wheel's contact frame on the terrain maps,
//                                R_z, the tire law (Eq. 15, or the Bekker-Wong law where a soil
//                                is under the wheel: its ruts and ground depths into next),
//                                forces into qfrc_passive; the chassis' drag;
//                                stage_steer: the steer command, Ackermann, the wheels' servos
//   ACTUATOR  (mj_fwdActuation)  stage_drive: throttle -> power unit torque, or speed -> the
//                                governor's torque on the driver's omega_0*, or power -> its
//                                launch under the governor, then power mode, or torque -> the
//                                limited T_in; u_hept (or the controller's u_cmd) -> ring
//                                servo -> the brake (the ring's friction row, or an eddy torque);
//                                stage_diffs: the Torsen and clutch differentials' friction rows,
//                                the torque-vectoring clutches' rows at their commanded torques
//   SENSOR    (mj_sensorAcc)     stage_outputs: the step's forces and driveline torques, the
//                                indices, what the next instant measures, the route's progress
//   advance   (after integration) the next state is committed, the work integrals grow
// compute writes only plugin_data's scratch and MuJoCo's force arrays, never plugin_state:
// mj_forward may run any number of times (viewers, finite differences) without changing it.
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hemob.h"
#include "laws.h"

static const char* kCorners[4] = {"FL", "FR", "RL", "RR"};

// ids resolved once per mjData (init), and the scratch a step's compute writes
typedef struct {
  int par_adr, map_adr, map_size;
  int site[4], body[4], dof_spin[4], eq_wheel[4];
  double wheel_coef[4];
  int body_chassis, site_imu;
  int act_throttle, act_uhept, act_steer, act_speed, act_power, act_torque, act_vstar, dof_in, dof_ring;
  int dof_shaft[3];                // the shafts of p_shaft: input, then ring and carrier or the two props
  int act_tv[2];                   // the vectoring clutches' torque commands tv_left, tv_right (-1: the law's)
  int drive;                       // hemob_params drive: 0 throttle, 1 speed, 2 power, 3 torque
  int kctrl;                       // hemob_params kctrl: the u controller (HM_KCTRL_*)
  int steer_dofs;                  // the steer dofs resolved (actuator steer, or lane keeping steers)
  int path_n, route_adr;           // the driver's path: the route table (-1: the line y = 0)
  int dof_steer[2], qpos_steer[2];
  // the differentials center, front, rear: outputs' dofs (-1: none), gear equality, relative
  // tendon <name>_rel (Torsen, clutch), lock equality <name>_lock (locked), the outputs' coefficient
  int diff_dof[3][2], diff_geq[3], diff_ten[3], diff_leq[3];
  double diff_coef[3];
  // the torque-vectoring rear axle (diff_code[2] 4): its clutches' tendons <rear>_tvl, _tvr
  // (c*q_prop - q_wheel), the prop's dof, c (the clutch shaft's speed per prop speed)
  int tv_ten[2], tv_prop;
  double tv_od;
  // scratch: the state this step ends in (committed by advance) and its outputs
  hm_state next;
  hm_out out;
  double qvel_in, qvel_ring, qvel_spin[4];  // speeds at the step's start (midpoint work)
  double qvel_diff[3][2];
  double qvel_tvprop;              // the vectoring clutches' prop speed at the step's start
  double wpos[8];                  // the wheel centres' x, y this step (the controller's next query)
} hm_instance;

// the default path: the line y = 0 along +x (hemob_mj.physics.route.Route.line)
static const double kLine[12] = {0.0, 0.0, 0.0, 0.0, 0.0, 1.0e3, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0e3};

static const double* path_of(const mjModel* m, const hm_instance* p) {
  return p->route_adr >= 0 ? m->numeric_data + p->route_adr : kLine;
}

static const hm_params* params(const mjModel* m, const hm_instance* p) {
  return (const hm_params*)(m->numeric_data + p->par_adr);
}

static int id(const mjModel* m, int type, const char* fmt, const char* corner) {
  char name[64];
  snprintf(name, sizeof(name), fmt, corner);
  return mj_name2id(m, type, name);
}

// ---------------------------------------------------------------- stages
// the constraint row of an object (an equality, a friction dof or tendon), -1 if none
static int efc_row(const mjData* d, int type, int obj) {
  const int lo = type == mjCNSTR_EQUALITY ? 0 : d->ne, hi = type == mjCNSTR_EQUALITY ? d->ne : d->ne + d->nf;
  for (int c = lo; c < hi; c++)
    if (d->efc_type[c] == type && d->efc_id[c] == obj) return c;
  return -1;
}

// a friction row's bound for this step (the model's frictionloss only makes the row exist;
// islands keep a copy of the bound)
static void set_friction(mjData* d, int c, double bound) {
  if (c < 0) return;
  d->efc_frictionloss[c] = bound;
  if (d->nisland > 0 && d->map_efc2iefc[c] >= 0) d->iefc_frictionloss[d->map_efc2iefc[c]] = bound;
}

static void stage_drive(const mjModel* m, mjData* d, hm_instance* p, const hm_state* st) {
  const hm_params* P = params(m, p);
  const double dt = m->opt.timestep;
  const double w0 = d->qvel[p->dof_in];
  p->qvel_in = w0;
  double torque;
  if (p->drive == 1 || (p->drive == 2 && d->time < P->ramp[0])) {
    // the speed governor on the driver's omega_0* (this step's: an instant's is fresh); the
    // power protocol's launch: the governor's torque within the power command
    double g[2];
    hm_governor_step(st->gov_i[0], p->next.w0_cmd[0], w0, dt, P->gov_kp[0], P->gov_ki[0], P->torque_max[0],
                     P->power_max[0], g);
    p->next.gov_i[0] = g[0];
    torque = p->drive == 1 ? g[1] : hm_power_capped(g[1], d->ctrl[p->act_power], w0);
    d->actuator_force[p->drive == 1 ? p->act_speed : p->act_power] = torque;
  } else if (p->drive == 2) {
    // after the launch: the power command, T = P/max(|omega_0|, omega_min) within the limits
    torque = hm_power_torque(d->ctrl[p->act_power], w0, P->torque_max[0], P->power_max[0]);
    d->actuator_force[p->act_power] = torque;
  } else if (p->drive == 3) {
    // the torque protocol: the commanded T_in within the power unit's limits
    torque = hm_torque_limit(d->ctrl[p->act_torque], w0, P->torque_max[0], P->power_max[0]);
    d->actuator_force[p->act_torque] = torque;
  } else {
    const double throttle = hm_clip(d->ctrl[p->act_throttle], 0.0, 1.0);
    torque = hm_power_torque(throttle * P->power_max[0], w0, P->torque_max[0], P->power_max[0]);
    d->actuator_force[p->act_throttle] = torque;
  }
  p->out.t_in[0] = torque;
  p->out.omega0[0] = w0;
  if (p->act_uhept < 0) return;
  const int ring = p->dof_ring;
  p->qvel_ring = d->qvel[ring];
  const double du = P->u_rate[0] * dt;
  // the u command: the built-in controller's of the last instant (the u_hept actuator's
  // control ignored), or the u_hept actuator's
  const double u_cmd = p->kctrl != HM_KCTRL_NONE ? p->next.ucmd[0] : d->ctrl[p->act_uhept];
  p->out.u_cmd[0] = u_cmd;
  const double u_ref = st->u_ref[0] + hm_min(hm_max(u_cmd - st->u_ref[0], -du), du);
  hm_brake b;
  hm_brake_step(st->brake_i[0], st->brake_field[0], u_ref, w0, d->qvel[ring], dt, P->K[0], P->u_lock[0],
                P->servo_kp[0], P->servo_ki[0], P->brake_capacity[0], P->brake_eddy[0] != 0.0,
                P->eddy_omega_c[0], P->eddy_tau[0], &b);
  p->next.u_ref[0] = u_ref;
  p->next.brake_i[0] = b.integral;
  p->next.brake_field[0] = b.field;
  p->out.u_ref[0] = u_ref;
  p->out.omega_ring[0] = d->qvel[ring];
  d->actuator_force[p->act_uhept] = b.torque;   // the eddy brake's torque (0 for the ideal one)
  // the ideal brake holds like dry friction: the ring's friction row, its bound set here
  set_friction(d, efc_row(d, mjCNSTR_FRICTION_DOF, ring), b.frictionloss);
}

// the Torsen and clutch-pack differentials: the friction on each one's relative tendon
// 1/2*(q_a - q_b), whose force is the torque difference between its outputs, bounded by the
// limit of its input torque of the step before (hm_diff_friction); locked ones are MuJoCo's
// equality on that tendon, open ones nothing
static void stage_diffs(const mjModel* m, mjData* d, hm_instance* p, const hm_state* st) {
  const hm_params* P = params(m, p);
  for (int k = 0; k < 3; k++) {
    if (p->diff_dof[k][0] < 0) continue;
    p->qvel_diff[k][0] = d->qvel[p->diff_dof[k][0]];
    p->qvel_diff[k][1] = d->qvel[p->diff_dof[k][1]];
    const int code = (int)P->diff_code[k];
    if (code == HM_DIFF_TORSEN || code == HM_DIFF_CLUTCH)
      set_friction(d, efc_row(d, mjCNSTR_FRICTION_TENDON, p->diff_ten[k]),
                   hm_diff_friction(code, st->diff_tin[k], P->diff_bias[0], P->diff_pre[0], P->diff_ramp[0]));
    if (code == HM_DIFF_VECTORING) {
      // the clutches' torques its controller commands (this step's: an instant's is fresh)
      p->qvel_tvprop = d->qvel[p->tv_prop];
      for (int j = 0; j < 2; j++) {
        set_friction(d, efc_row(d, mjCNSTR_FRICTION_TENDON, p->tv_ten[j]), p->next.tv_cmd[j]);
        p->out.tv_cmd[j] = p->next.tv_cmd[j];
      }
    }
  }
}

static void stage_tires(const mjModel* m, mjData* d, hm_instance* p, const hm_state* st) {
  const hm_params* P = params(m, p);
  const double dt = m->opt.timestep;
  const double* maps = m->numeric_data + p->map_adr;
  const int nx = (int)P->map_nx[0], ny = (int)P->map_ny[0];
  const int nsamp = (int)P->nsamp[0], mid = (int)P->mid[0];
  const mjtNum zero3[3] = {0, 0, 0};
  const int soil = P->soil[0] != 0.0;
  // the ruts and ground depths this step ends in, in next: the front wheels write the ruts
  // the rear wheels read in the same step
  for (int i = 0; i < 4; i++) {
    const mjtNum* xm = d->site_xmat + 9 * p->site[i];
    const double a0 = xm[1], a1 = xm[4], a2 = xm[7];   // the axle: the site's y axis
    const mjtNum* pos = d->site_xpos + 3 * p->site[i];
    const double p0 = pos[0], p1 = pos[1], p2 = pos[2];
    p->wpos[2 * i] = p0;
    p->wpos[2 * i + 1] = p1;
    const double nrm = 1.0 / sqrt(a0 * a0 + a1 * a1);
    double acc[3] = {0, 0, 0}, smp[6], mu = 0, kk = 0, fr = 0;
    for (int j = 0; j < nsamp; j++) {
      const double o = P->offsets[j];
      const double px = p0 + (a1 * nrm) * o;
      const double py = p1 - (a0 * nrm) * o;
      if (j == mid) {
        hm_sample_point(maps, px, py, P->map_x0[0], P->map_dx[0], nx, P->map_y0[0], P->map_dy[0], ny, smp);
        mu = smp[3]; kk = smp[4]; fr = smp[5];
      } else {
        hm_sample_height_point(maps, px, py, P->map_x0[0], P->map_dx[0], nx, P->map_y0[0], P->map_dy[0], ny, smp);
      }
      for (int q = 0; q < 3; q++) acc[q] += smp[q];
    }
    const double h = acc[0] / nsamp, hx = acc[1] / nsamp, hy = acc[2] / nsamp;
    const double inv = 1.0 / sqrt(1.0 + hx * hx + hy * hy);
    const double nx_ = -hx * inv, ny_ = -hy * inv, nz_ = inv;
    double ex0 = a1 * nz_ - a2 * ny_, ex1 = a2 * nx_ - a0 * nz_, ex2 = a0 * ny_ - a1 * nx_;
    const double inv_e = 1.0 / sqrt(ex0 * ex0 + ex1 * ex1 + ex2 * ex2);
    ex0 = ex0 * inv_e; ex1 = ex1 * inv_e; ex2 = ex2 * inv_e;
    const double ey0 = ny_ * ex2 - nz_ * ex1, ey1 = nz_ * ex0 - nx_ * ex2, ey2 = nx_ * ex1 - ny_ * ex0;
    mjtNum vel[6];
    mj_objectVelocity(m, d, mjOBJ_SITE, p->site[i], vel, 0);   // as the framelinvel sensor
    const double vx_ = vel[3], vy_ = vel[4], vz_ = vel[5];
    const double defl = P->tire_r[0] - (p2 - h) * inv;
    const double defl_rate = -(vx_ * nx_ + vy_ * ny_ + vz_ * nz_);
    const double v_x = vx_ * ex0 + vy_ * ex1 + vz_ * ex2;
    const double v_y = vx_ * ey0 + vy_ * ey1 + vz_ * ey2;
    const double omega = d->qvel[p->dof_spin[i]];
    p->qvel_spin[i] = omega;
    const double r_w = P->r_w[i];
    // the soil under the wheel centre (the Bekker-Wong or the cone-index law), or Eq. 15 (row -1)
    const int row = soil ? hm_soil_row(P, maps, p0, p1) : -1;
    const int cone = row >= 0 && P->soil_law[row] != 0.0;
    double r_z, t_hyst = 0.0;
    hm_wheel w;
    p->out.sinkage[i] = p->out.r_c[i] = p->out.bn[i] = 0.0;
    if (row < 0 || cone) {
      double dfl = defl;
      if (soil) dfl -= hm_hard_ground(st, &p->next, i, v_x, omega, r_w, dt);   // climbing out of a sinkage
      r_z = hm_normal_force(dfl, defl_rate, P->tire_k[0], P->tire_c[0]);
      if (!cone) {
        hm_wheel_step(st->slip[i], st->tan_a[i], omega, r_w, v_x, v_y, r_z, mu, kk, fr, P->sigma[0], P->v_eps[0],
                      P->k_alpha[0], P->zeta[0], P->j_spin[0], P->m_corner[0], dt, &w);
      } else {
        // the cone-index law (cone.c) on the tire's radial model: no sinkage, delta its deflection
        hm_cone_wheel cw;
        hm_cone_step(st->slip[i], st->tan_a[i], omega, r_w, v_x, v_y, r_z, dfl, P->soil_ci[row], P->tire_b[0],
                     2.0 * P->tire_r[0], P->tire_h[0], P->sigma[0], P->v_eps[0], P->k_alpha[0], P->zeta[0],
                     P->j_spin[0], P->m_corner[0], dt, &cw);
        w.s = cw.s; w.tan_a = cw.tan_a; w.f_x = cw.f_x; w.f_y = cw.f_y; w.r_x = cw.r_x;
        mu = cw.mu; kk = cw.k; fr = cw.f_r; t_hyst = cw.t_hyst;
        p->out.bn[i] = cw.bn;
      }
    } else {
      hm_soil_wheel sw;
      hm_soil_tire(P, st, &p->next, i, row, p0, p1, defl, defl_rate, omega, r_w, v_x, v_y, dt, &sw);
      w.s = sw.s; w.tan_a = sw.tan_a; w.f_x = sw.f_x; w.f_y = sw.f_y; w.r_x = sw.r_x;
      r_z = sw.r_z; mu = sw.mu; kk = sw.k; fr = sw.f_r;
      p->out.sinkage[i] = sw.sinkage;
      p->out.r_c[i] = sw.r_c;
    }
    p->next.slip[i] = w.s;
    p->next.tan_a[i] = w.tan_a;
    const double g0 = w.f_x * ex0 + w.f_y * ey0, g1 = w.f_x * ex1 + w.f_y * ey1, g2 = w.f_x * ex2 + w.f_y * ey2;
    // the force at the wheel's centre of mass (its centre), and the traction's moment about
    // it from the contact point r_w below the centre along the ground's normal
    const mjtNum f[3] = {g0 + w.r_x * ex0 + r_z * nx_, g1 + w.r_x * ex1 + r_z * ny_, g2 + w.r_x * ex2 + r_z * nz_};
    const double rn = -r_w;
    mjtNum t[3] = {rn * (ny_ * g2 - nz_ * g1), rn * (nz_ * g0 - nx_ * g2), rn * (nx_ * g1 - ny_ * g0)};
    if (t_hyst != 0.0) {
      // the cone-index law's hysteresis torque about the spin joint's axis (omega > 0 about it)
      const mjtNum* ax = d->xaxis + 3 * m->dof_jntid[p->dof_spin[i]];
      for (int q = 0; q < 3; q++) t[q] += t_hyst * ax[q];
    }
    p->out.t_hyst[i] = t_hyst;
    const int b = p->body[i];
    mj_applyFT(m, d, f, t, d->xipos + 3 * b, b, d->qfrc_passive);
    p->out.f_x[i] = w.f_x; p->out.f_y[i] = w.f_y; p->out.r_x[i] = w.r_x; p->out.r_z[i] = r_z;
    p->out.v_x[i] = v_x; p->out.omega[i] = omega; p->out.mu[i] = mu; p->out.k[i] = kk; p->out.f_r[i] = fr;
    p->out.slip[i] = w.s;
  }
  // the chassis' aerodynamic drag, at its centre of mass
  mjtNum cv[6];
  mj_objectVelocity(m, d, mjOBJ_SITE, p->site_imu, cv, 0);
  const double c0 = cv[3], c1 = cv[4], c2 = cv[5];
  const double sp = sqrt(c0 * c0 + c1 * c1 + c2 * c2);
  const mjtNum fd[3] = {-P->drag[0] * sp * c0, -P->drag[0] * sp * c1, -P->drag[0] * sp * c2};
  const int cb = p->body_chassis;
  mj_applyFT(m, d, fd, zero3, d->xipos + 3 * cb, cb, d->qfrc_passive);
}

// the steer actuator: the mean front steer angle delta (the bicycle model's front wheel),
// Ackermann to the two wheels, tan(delta_L,R) = L*tan(delta)/(L -+ t/2*tan(delta)), each held by a
// servo of stiffness steer_kp (the torques enter as the plugin's passive forces)
static void stage_steer(const mjModel* m, mjData* d, hm_instance* p) {
  if (!p->steer_dofs) return;
  const hm_params* P = params(m, p);
  const double lim = P->steer_max[0];
  // the steer actuator's command, or lane keeping's (the driver's instants)
  const double cmd = p->act_steer >= 0 ? d->ctrl[p->act_steer] : p->next.steer_cmd[0];
  const double delta = hm_clip(cmd, -lim, lim);
  const double tn = tan(delta), L = P->wheelbase[0], h = 0.5 * P->track[0];
  const double side[2] = {L * tn / (L - h * tn), L * tn / (L + h * tn)};   // FL, FR
  for (int i = 0; i < 2; i++) {
    const double target = hm_clip(atan(side[i]), -lim, lim);
    p->out.steer[i] = target;
    d->qfrc_passive[p->dof_steer[i]] += P->steer_kp[0] * (target - d->qpos[p->qpos_steer[i]]);
  }
}

// the driveline torque on each wheel: its gear equality's constraint force (this step's,
// intact until the next mj_forward)
static void wheel_torques(const mjData* d, hm_instance* p) {
  for (int i = 0; i < 4; i++) {
    const int c = efc_row(d, mjCNSTR_EQUALITY, p->eq_wheel[i]);
    p->out.torque[i] = p->wheel_coef[i] * (c >= 0 ? d->efc_force[c] : 0.0);
  }
}

// the torque-vectoring axle k's clutches: their friction forces
// F (rows with the bound of the commanded torque), each wheel's torque less its clutch's F, the
// torque and speed differences, and the power the clutches dissipate, sum |F*(c*w_prop - w_wheel)|
static void vectoring_readback(const mjData* d, hm_instance* p, int k) {
  hm_out* o = &p->out;
  const double w_od = p->tv_od * p->qvel_tvprop;
  double pw = 0.0;
  for (int j = 0; j < 2; j++) {
    const int c = efc_row(d, mjCNSTR_FRICTION_TENDON, p->tv_ten[j]);
    const double f = c >= 0 ? d->efc_force[c] : 0.0;
    o->tv_f[j] = f;
    o->torque[2 * k - 2 + j] -= f;
    pw += fabs(f * (w_od - p->qvel_diff[k][j]));
  }
  const int g = efc_row(d, mjCNSTR_EQUALITY, p->diff_geq[k]);
  o->diff_tin[k] = 2.0 * p->diff_coef[k] * (g >= 0 ? d->efc_force[g] : 0.0);
  o->diff_dt[k] = o->tv_f[1] - o->tv_f[0];
  o->diff_dw[k] = p->qvel_diff[k][0] - p->qvel_diff[k][1];
  o->diff_p[k] = pw;
}

// each differential's input torque (its gear equality's force on its outputs), the torque
// difference between its outputs (the force of its lock equality or friction row on the
// relative tendon: dT = F, shared by an axle's wheels as +-F/2), its outputs' speed
// difference at the step's start and the power its friction dissipates, |F*dw/2|
static void diff_readback(const mjModel* m, const mjData* d, hm_instance* p) {
  const hm_params* P = params(m, p);
  hm_out* o = &p->out;
  for (int k = 0; k < 3; k++) {
    o->diff_dt[k] = o->diff_dw[k] = o->diff_p[k] = o->diff_tin[k] = 0.0;
    if (p->diff_dof[k][0] < 0) continue;
    const int code = (int)P->diff_code[k];
    if (code == HM_DIFF_VECTORING) {
      vectoring_readback(d, p, k);
      continue;
    }
    int c = -1;
    if (code == HM_DIFF_LOCKED) c = efc_row(d, mjCNSTR_EQUALITY, p->diff_leq[k]);
    else if (code == HM_DIFF_TORSEN || code == HM_DIFF_CLUTCH) c = efc_row(d, mjCNSTR_FRICTION_TENDON, p->diff_ten[k]);
    const double f = c >= 0 ? d->efc_force[c] : 0.0;
    if (k > 0 && f != 0.0) {
      o->torque[2 * k - 2] += 0.5 * f;
      o->torque[2 * k - 1] -= 0.5 * f;
    }
    const int g = efc_row(d, mjCNSTR_EQUALITY, p->diff_geq[k]);
    const double dw = p->qvel_diff[k][0] - p->qvel_diff[k][1];
    o->diff_tin[k] = 2.0 * p->diff_coef[k] * (g >= 0 ? d->efc_force[g] : 0.0);
    o->diff_dt[k] = f;
    o->diff_dw[k] = dw;
    o->diff_p[k] = fabs(0.5 * f * dw);
  }
}

// the chassis as hemob's sensors give it (the imu site's framepos, framequat, framelinvel,
// frameangvel): c = (x, y, yaw, V_x = cos(yaw)*v_x + sin(yaw)*v_y, yaw rate)
static void chassis_measure(const mjModel* m, const mjData* d, const hm_instance* p, double c[5]) {
  mjtNum q[4], cv[6];
  mju_mulQuat(q, d->xquat + 4 * m->site_bodyid[p->site_imu], m->site_quat + 4 * p->site_imu);   // framequat
  const double yaw = atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] * q[2] + q[3] * q[3]));
  mj_objectVelocity(m, d, mjOBJ_SITE, p->site_imu, cv, 0);                                  // framelinvel
  c[0] = d->site_xpos[3 * p->site_imu];
  c[1] = d->site_xpos[3 * p->site_imu + 1];
  c[2] = yaw;
  c[3] = cos(yaw) * cv[3] + sin(yaw) * cv[4];
  c[4] = cv[2];
}

// the mobility indices of the step's state: its tire forces, the shafts' and the chassis'
// speeds at the step's start, the measured u_HE-PTU; and what the driver's next instant
// measures of it (the chassis, r_a*^0, F_x) and, on a route, the chassis point's place on it
static void stage_indices(const mjModel* m, const mjData* d, hm_instance* p) {
  const hm_params* P = params(m, p);
  hm_out* o = &p->out;
  double c[5];
  chassis_measure(m, d, p, c);
  o->v_x_chassis[0] = c[3];
  const double w0 = d->qvel[p->dof_in];
  o->u_meas[0] = p->act_uhept < 0 ? 1.0 : hm_u_measured(w0, o->omega[0], o->omega[1], d->qvel[p->dof_ring],
                                                       P->u_fd[0], P->K[0], P->u_lock[0], p->next.u_ref[0]);
  hm_indices ix;
  hm_state_indices(o->f_x, o->mu, o->r_z, o->k, P->r_w, P->r_z_static[0], w0, o->v_x_chassis[0],
                   o->u_meas[0], P->u_fd[0], &ix);
  for (int i = 0; i < 4; i++) o->wmi[i] = ix.wmi[i];
  o->vmi[0] = ix.vmi;
  o->eta_vmp[0] = ix.eta_vmp;
  o->s_delta_a[0] = ix.s_delta_a;
  o->r_a0[0] = ix.r_a0;
  o->r_a_star0[0] = ix.r_a_star0;
  o->v_a[0] = ix.v_a;
  o->v_a_star[0] = ix.v_a_star;
  o->m_h[0] = ix.m_h[0];
  o->m_h[1] = ix.m_h[1];
  o->k_a[0] = ix.k_a[0];
  o->k_a[1] = ix.k_a[1];
  hm_state* n = &p->next;
  n->m_set[0] = 1.0;
  n->m_xy[0] = c[0];
  n->m_xy[1] = c[1];
  n->m_yaw[0] = c[2];
  n->m_vx[0] = c[3];
  n->m_yaw_rate[0] = c[4];
  n->m_ras[0] = ix.r_a_star0;
  for (int i = 0; i < 4; i++) {
    n->m_fx[i] = o->f_x[i];
    n->m_rz[i] = o->r_z[i];
    n->m_mu[i] = o->mu[i];
    n->m_k[i] = o->k[i];
    n->m_omega[i] = o->omega[i];
  }
  for (int q = 0; q < 8; q++) n->m_wpos[q] = p->wpos[q];
  // the built-in controller's estimates and choice (hemob's diagnostics of the adaptive one)
  const int est = p->kctrl == HM_KCTRL_ADAPTIVE;
  for (int i = 0; i < 4; i++) {
    o->mu_hat[i] = est ? n->theta[2 * i] : 0.0;
    o->k_hat[i] = est ? n->theta[2 * i + 1] : 0.0;
  }
  o->u_choice[0] = p->kctrl != HM_KCTRL_NONE ? n->ulast[0] : 0.0;
  if (P->route[0] != 0.0) {        // the route's progress
    double pr[5];
    hm_project(path_of(m, p), p->path_n, (int)n->route_idx[0], c[0], c[1], pr);
    n->route_idx[0] = pr[0];
    n->s_route[0] = pr[1];
    n->e_y[0] = pr[2];
  }
  o->omega0_cmd[0] = n->w0_cmd[0];
  o->v_star[0] = n->v_star[0];
  o->steer_cmd[0] = n->steer_cmd[0];
  o->f_demand[0] = n->f_demand[0];
  o->s_route[0] = n->s_route[0];
  o->e_y[0] = n->e_y[0];
}

// the built-in HE-PTU controller at a control instant, after the driver (hm_ctrl_instant): the step before's slips, forces, loads, mu_px, k and wheel centres (none
// measured yet: zeros, as hemob's first instant sees the reset state), the driver's fresh force
// demand; its estimates, filtered demand, choice and command into next
static void ctrl_instant(const mjModel* m, const hm_instance* p, const hm_state* st, hm_state* n) {
  const hm_params* P = params(m, p);
  hm_ctrl_params cp;
  cp.kind = P->kctrl[0];
  cp.soil = P->soil[0];
  cp.ctrl_dt = P->ctrl_dt[0];
  cp.qs_tau = P->qs_tau[0];
  for (int i = 0; i < 4; i++) cp.r_w[i] = P->r_w[i];
  cp.u_fd = P->u_fd[0];
  cp.K = P->K[0];
  cp.u_lock = P->u_lock[0];
  cp.u_max = P->u_max[0];
  cp.qs_iter = P->qs_iter[0];
  cp.qs_power = P->qs_power[0];
  cp.qs_bw = P->qs_bw[0];
  cp.qs_margin = P->qs_margin[0];
  cp.ka_lam = P->ka_lam[0];
  cp.ka_smin = P->ka_smin[0];
  cp.ka_noise2 = P->ka_noise2[0];
  cp.n_cand = P->n_cand[0];
  memcpy(cp.u, P->cand, sizeof(cp.u));
  const hm_grid g = {P->map_x0[0], P->map_dx[0], P->map_y0[0], P->map_dy[0], (int)P->map_nx[0], (int)P->map_ny[0],
                     m->numeric_data + p->map_adr};
  hm_ctrl_input in;
  const int meas = st->m_set[0] != 0.0;
  for (int i = 0; i < 4; i++) {
    in.slip[i] = st->slip[i];
    in.f_x[i] = meas ? st->m_fx[i] : 0.0;
    in.r_z[i] = meas ? st->m_rz[i] : 0.0;
    in.mu[i] = meas ? st->m_mu[i] : 0.0;
    in.k[i] = meas ? st->m_k[i] : 0.0;
    in.wpos[3 * i] = meas ? st->m_wpos[2 * i] : 0.0;
    in.wpos[3 * i + 1] = meas ? st->m_wpos[2 * i + 1] : 0.0;
    in.wpos[3 * i + 2] = 0.0;
  }
  in.f_demand = n->f_demand[0];
  hm_ctrl_state cs, cn;
  memcpy(cs.theta, st->theta, sizeof(cs.theta));
  memcpy(cs.cov, st->pcov, sizeof(cs.cov));
  cs.demand = st->demand[0];
  cs.demand_set = st->dset[0];
  cs.u_last = st->ulast[0];
  cs.u_cmd = st->ucmd[0];
  hm_ctrl_instant(&cp, &g, &in, &cs, &cn);
  memcpy(n->theta, cn.theta, sizeof(cn.theta));
  memcpy(n->pcov, cn.cov, sizeof(cn.cov));
  n->demand[0] = cn.demand;
  n->dset[0] = cn.demand_set;
  n->ulast[0] = cn.u_last;
  n->ucmd[0] = cn.u_cmd;
}

// a control instant of the built-in driver (under the torque drive lane
// keeping's alone, as hemob's) when the step count is a multiple of the control period, from the measurements of the step before (the state's m_
// fields; none yet: the state now, as hemob's first instant measures the reset state, its
// forces zero): V*(t), no faster than the route's planned speed at the front axle,
// omega_0* = V*/r_a*^0, the force demand, lane keeping's steer. Into the scratch next state
// (the ACTUATOR stage's governor reads omega_0*, stage_steer the steer).
static void stage_instant(const mjModel* m, const mjData* d, hm_instance* p, const hm_state* st) {
  const hm_params* P = params(m, p);
  hm_state* n = &p->next;      // the state so far: this step's copy of plugin_state (compute)
  n->m_set[0] = 0.0;          // until the sensor stage measures this step
  if (p->drive == 0) return;
  const long csteps = (long)P->ctrl_steps[0];
  if (csteps < 1 || ((long)st->steps[0]) % csteps != 0) return;
  double c[5], ras = st->m_ras[0], fx[4], s_route = st->s_route[0];
  int ridx = (int)st->route_idx[0];
  if (st->m_set[0] != 0.0) {
    c[0] = st->m_xy[0]; c[1] = st->m_xy[1]; c[2] = st->m_yaw[0]; c[3] = st->m_vx[0]; c[4] = st->m_yaw_rate[0];
    for (int i = 0; i < 4; i++) fx[i] = st->m_fx[i];
  } else {
    chassis_measure(m, d, p, c);
    static const double zero4[4] = {0, 0, 0, 0}, one4[4] = {1, 1, 1, 1};
    hm_indices ix;
    hm_state_indices(zero4, one4, zero4, one4, P->r_w, P->r_z_static[0], 0.0, 0.0, 1.0, P->u_fd[0], &ix);
    ras = ix.r_a_star0;
    for (int i = 0; i < 4; i++) fx[i] = 0.0;
    if (P->route[0] != 0.0) {
      double pr[5];
      hm_project(path_of(m, p), p->path_n, 0, c[0], c[1], pr);
      ridx = 0;             // the start: the projection from segment 0, its index not kept
      s_route = pr[1];
    }
  }
  const double t = d->time;
  // none before the first instant: NaN, as S_VSTAR and S_VXPREV (the state keeps no NaN)
  const int first = st->instants[0] == 0.0;
  const double vs_prev = first ? NAN : st->v_star[0], vx_prev = first ? NAN : st->vx_prev[0];
  const double v_x = c[3];
  double a_des = NAN;       // the torque protocol has no driver: its instants are lane keeping's
  if (p->drive != 3) {
    // V*: the v_star actuator's (a V*(t) profile, the caller's at each instant), or the ramp
    // to the speed command's, or the power protocol's launch toward launch_speed
    const double target = p->drive == 1 ? d->ctrl[p->act_speed] : P->launch_speed[0];
    double v_star = p->act_vstar >= 0 ? d->ctrl[p->act_vstar] : hm_target_speed(t, target, P->ramp[0], P->v0[0]);
    if (P->route[0] != 0.0) v_star = hm_min(v_star, hm_planned_speed(path_of(m, p), p->path_n, ridx, s_route + P->lk_a[0]));
    // the driver asks for V*'s acceleration under the speed protocol, and during the power one's launch
    double dc[2];
    hm_driver_command(v_star, vs_prev, p->drive == 1 || t < P->ramp[0], ras, P->ctrl_dt[0], dc);
    n->w0_cmd[0] = dc[0];
    n->v_star[0] = v_star;
    a_des = dc[1];
  }
  n->f_demand[0] = hm_force_demand(fx, P->mass[0], a_des, v_x, vx_prev, P->ctrl_dt[0]);
  n->vx_prev[0] = v_x;
  n->instants[0] = st->instants[0] + 1.0;
  double lk = st->lk_idx[0];
  n->steer_cmd[0] = hm_path_steer(path_of(m, p), p->path_n, &lk, c[0], c[1], c[2], v_x, c[4], P->lk_a[0],
                                  P->lk_max[0], P->lk_ke[0], P->lk_kr[0], P->lk_vs[0]);
  n->lk_idx[0] = lk;
  // the torque-vectoring clutches' law (after the driver's instant), on the rear
  // wheels' spins and the yaw rate of the step before, the instant's V_x and lane keeping's steer;
  // or the caller's commands of this instant (a controller of its own: Simulation._apply_vectoring's
  // clip to [0, capacity], S_TV_CMD), held until the next instant as the law's
  if (p->act_tv[0] >= 0)
    for (int j = 0; j < 2; j++) n->tv_cmd[j] = hm_min(hm_max(d->ctrl[p->act_tv[j]], 0.0), P->tv_cap[0]);
  else if ((int)P->diff_code[2] == HM_DIFF_VECTORING)
    hm_tv_law(st->m_set[0] != 0.0 ? st->m_omega[2] : 0.0, st->m_set[0] != 0.0 ? st->m_omega[3] : 0.0, v_x,
              n->steer_cmd[0], c[4], P->tv_kslip[0], P->tv_band[0], P->tv_kyaw[0], P->tv_cap[0], P->tv_wb[0],
              n->tv_cmd);
  if (p->kctrl != HM_KCTRL_NONE) ctrl_instant(m, p, st, n);
}

// the ring brake's torque this step (magnitude): the ideal brake's friction-row force, or
// the eddy brake's actuator torque
static void brake_torque(const mjData* d, hm_instance* p) {
  if (p->act_uhept < 0) return;
  const int c = efc_row(d, mjCNSTR_FRICTION_DOF, p->dof_ring);
  p->out.t_brake[0] = fabs(c >= 0 ? -d->efc_force[c] : d->actuator_force[p->act_uhept]);
}

static void stage_outputs(const mjModel* m, mjData* d, hm_instance* p, int instance) {
  wheel_torques(d, p);
  diff_readback(m, d, p);
  brake_torque(d, p);
  stage_indices(m, d, p);
  // the shafts' power, from the step's qvel (before its integration) and qacc, in their order
  double ps = 0.0;
  for (int k = 0; k < 3; k++)
    if (p->dof_shaft[k] >= 0) {
      const int v = p->dof_shaft[k];
      ps += m->dof_armature[v] * d->qvel[v] * d->qacc[v];
    }
  p->out.p_shaft[0] = ps;
  for (int s = 0; s < m->nsensor; s++) {
    if (m->sensor_type[s] != mjSENS_PLUGIN || m->sensor_plugin[s] != instance) continue;
    memcpy(d->sensordata + m->sensor_adr[s], &p->out, sizeof(hm_out));
  }
}

// ---------------------------------------------------------------- plugin callbacks
static int nstate(const mjModel* m, int instance) { return HM_NSTATE; }
static int nsensordata(const mjModel* m, int instance, int sensor_id) { return HM_NOUT; }

static int fail(hm_instance* p, const char* msg, const char* what) {
  mju_warning("hemob.vehicle: %s%s", msg, what ? what : "");
  free(p);
  return -1;
}

static int init(const mjModel* m, mjData* d, int instance) {
  hm_instance* p = (hm_instance*)calloc(1, sizeof(hm_instance));
  if (!p) return -1;
  const int np = mj_name2id(m, mjOBJ_NUMERIC, "hemob_params");
  const int nm = mj_name2id(m, mjOBJ_NUMERIC, "hemob_maps");
  if (np < 0 || m->numeric_size[np] != HM_NPARAMS) return fail(p, "needs <numeric name=\"hemob_params\"> of the plugin's layout", 0);
  if (nm < 0) return fail(p, "needs <numeric name=\"hemob_maps\">", 0);
  p->par_adr = m->numeric_adr[np];
  p->map_adr = m->numeric_adr[nm];
  p->map_size = m->numeric_size[nm];
  const hm_params* P = params(m, p);
  if ((int)P->version[0] != HM_LAYOUT_VERSION) return fail(p, "hemob_params: another layout version", 0);
  if (!(P->map_planes[0] == 4.0 || P->map_planes[0] == 5.0))
    return fail(p, "hemob_params: map_planes is 4 or 5", 0);
  if (P->map_nx[0] < 2 || P->map_ny[0] < 2 || P->map_planes[0] * P->map_nx[0] * P->map_ny[0] != (double)p->map_size)
    return fail(p, "hemob_maps: not map_planes maps of map_nx*map_ny nodes", 0);
  if (P->soil[0] != 0.0) {
    if (P->soil_map[0] != 0.0 && P->map_planes[0] != 5.0)
      return fail(p, "hemob_params: soil_map needs the maps' 5th plane (map_planes 5)", 0);
    if (P->soil_nseg[0] < 0 || P->soil_nseg[0] > HM_MAX_SOIL_SEGMENTS || P->soil_course[0] >= HM_MAX_SOILS ||
        !(P->tire_b[0] > 0 && P->tire_p[0] > 0 && P->rut_dx[0] > 0))
      return fail(p, "hemob_params: the soil's segments, course, tire width, pressure or rut cell out of range", 0);
    // every soil row and patch index the stage may read lies within its table
    int bad = 0;
    for (int j = 0; j < (int)P->soil_nseg[0]; j++) bad |= !(P->soil_seg[4 * j + 3] < HM_MAX_SOILS);
    for (int j = 0; j < HM_MAX_SOIL_SEGMENTS; j++) bad |= !(P->soil_pat[j] < HM_MAX_SOILS);
    if (P->soil_map[0] != 0.0) {
      const double* pat = m->numeric_data + p->map_adr + 4 * (long)P->map_nx[0] * (long)P->map_ny[0];
      for (long q = 0; q < (long)P->map_nx[0] * (long)P->map_ny[0]; q++) bad |= !(pat[q] < HM_MAX_SOIL_SEGMENTS);
    }
    if (bad) return fail(p, "hemob_params or hemob_maps: a soil row or patch index beyond its table", 0);
    // a cone-index row: its law 1 (fine-grained), its CI and the tire's section height positive
    for (int j = 0; j < HM_MAX_SOILS; j++) {
      const double law = P->soil_law[j];
      bad |= !(law == 0.0 || (law == 1.0 && P->soil_ci[j] > 0.0 && isfinite(P->soil_ci[j]) && P->tire_h[0] > 0.0));
    }
    if (bad) return fail(p, "hemob_params: a soil row's law, cone index or the tire's section height out of range", 0);
  }
  if (P->nsamp[0] < 1 || P->nsamp[0] > HM_MAXSAMP || P->mid[0] < 0 || P->mid[0] >= P->nsamp[0])
    return fail(p, "hemob_params: nsamp or mid out of range", 0);
  for (int i = 0; i < 4; i++) {
    p->site[i] = id(m, mjOBJ_SITE, "%s_center", kCorners[i]);
    p->body[i] = id(m, mjOBJ_BODY, "%s_wheel", kCorners[i]);
    const int j = id(m, mjOBJ_JOINT, "%s_spin", kCorners[i]);
    if (p->site[i] < 0 || p->body[i] < 0 || j < 0) return fail(p, "no wheel site, body or spin joint for ", kCorners[i]);
    p->dof_spin[i] = m->jnt_dofadr[j];
    p->eq_wheel[i] = -1;
    for (int e = 0; e < m->neq && p->eq_wheel[i] < 0; e++) {
      if (m->eq_type[e] != mjEQ_TENDON) continue;
      const int ten = m->eq_obj1id[e];
      const char* tn = mj_id2name(m, mjOBJ_TENDON, ten);
      const size_t len = tn ? strlen(tn) : 0;
      if (len >= 4 && strcmp(tn + len - 4, "_rel") == 0) continue;   // a locked differential's weld
      for (int w = m->tendon_adr[ten]; w < m->tendon_adr[ten] + m->tendon_num[ten]; w++)
        if (m->wrap_type[w] == mjWRAP_JOINT && m->wrap_objid[w] == j) { p->eq_wheel[i] = e; p->wheel_coef[i] = m->wrap_prm[w]; }
    }
    if (p->eq_wheel[i] < 0) return fail(p, "no gear equality drives the wheel ", kCorners[i]);
  }
  static const char* kDiff[3] = {"center", "front", "rear"};
  static const char* kGear[3] = {"interaxle_diff", "front_diff", "rear_diff"};
  static const char* kOut[3][2] = {{"prop_front", "prop_rear"}, {"FL_spin", "FR_spin"}, {"RL_spin", "RR_spin"}};
  for (int k = 0; k < 3; k++) {
    char name[64];
    p->diff_dof[k][0] = p->diff_dof[k][1] = -1;
    p->diff_geq[k] = mj_name2id(m, mjOBJ_EQUALITY, kGear[k]);
    snprintf(name, sizeof(name), "%s_rel", kDiff[k]);
    p->diff_ten[k] = mj_name2id(m, mjOBJ_TENDON, name);
    snprintf(name, sizeof(name), "%s_lock", kDiff[k]);
    p->diff_leq[k] = mj_name2id(m, mjOBJ_EQUALITY, name);
    const int ja = mj_name2id(m, mjOBJ_JOINT, kOut[k][0]), jb = mj_name2id(m, mjOBJ_JOINT, kOut[k][1]);
    if (p->diff_geq[k] < 0 || ja < 0 || jb < 0) continue;   // no such differential (the HE-PTU's center)
    p->diff_dof[k][0] = m->jnt_dofadr[ja];
    p->diff_dof[k][1] = m->jnt_dofadr[jb];
    const int ten = m->eq_obj1id[p->diff_geq[k]];
    for (int w = m->tendon_adr[ten]; w < m->tendon_adr[ten] + m->tendon_num[ten]; w++)
      if (m->wrap_type[w] == mjWRAP_JOINT && m->wrap_objid[w] == ja) p->diff_coef[k] = m->wrap_prm[w];
    const int code = (int)P->diff_code[k];
    if (code == HM_DIFF_VECTORING) {
      snprintf(name, sizeof(name), "%s_tvl", kDiff[k]);
      p->tv_ten[0] = mj_name2id(m, mjOBJ_TENDON, name);
      snprintf(name, sizeof(name), "%s_tvr", kDiff[k]);
      p->tv_ten[1] = mj_name2id(m, mjOBJ_TENDON, name);
      if (k != 2 || p->tv_ten[0] < 0 || p->tv_ten[1] < 0 || m->tendon_frictionloss[p->tv_ten[0]] <= 0 ||
          m->tendon_frictionloss[p->tv_ten[1]] <= 0)
        return fail(p, "torque vectoring (the rear axle only) needs its clutches' tendons <name>_tvl, _tvr with "
                       "frictionloss > 0 (their friction rows): ", kDiff[k]);
      const int w = m->tendon_adr[p->tv_ten[0]];      // its first joint: the prop turning the case
      if (m->wrap_type[w] != mjWRAP_JOINT) return fail(p, "a vectoring clutch's first joint is the prop: ", kDiff[k]);
      p->tv_prop = m->jnt_dofadr[m->wrap_objid[w]];
      p->tv_od = m->wrap_prm[w];
    }
    if (code == HM_DIFF_LOCKED && p->diff_leq[k] < 0)
      return fail(p, "a locked differential needs its equality <name>_lock: ", kDiff[k]);
    if ((code == HM_DIFF_TORSEN || code == HM_DIFF_CLUTCH) &&
        !(p->diff_ten[k] >= 0 && m->tendon_frictionloss[p->diff_ten[k]] > 0))
      return fail(p, "a Torsen or clutch differential needs its tendon <name>_rel with frictionloss > 0 "
                     "(its friction row): ", kDiff[k]);
  }
  for (int k = 0; k < 3; k++)
    if (!(P->diff_code[k] >= HM_DIFF_OPEN && P->diff_code[k] <= (k == 2 ? HM_DIFF_VECTORING : HM_DIFF_CLUTCH)))
      return fail(p, "hemob_params: diff_code is 0 to 3 (the rear 0 to 4): ", kDiff[k]);
  for (int k = 0; k < 3; k++)
    if ((int)P->diff_code[k] != HM_DIFF_OPEN && p->diff_dof[k][0] < 0)
      return fail(p, "hemob_params: diff_code names a differential the driveline lacks: ", kDiff[k]);
  p->body_chassis = mj_name2id(m, mjOBJ_BODY, "chassis");
  p->site_imu = mj_name2id(m, mjOBJ_SITE, "imu");
  const int jin = mj_name2id(m, mjOBJ_JOINT, "input"), jring = mj_name2id(m, mjOBJ_JOINT, "ring");
  if (p->body_chassis < 0 || p->site_imu < 0 || jin < 0) return fail(p, "no chassis, imu site or input shaft", 0);
  p->dof_in = m->jnt_dofadr[jin];
  p->dof_ring = jring >= 0 ? m->jnt_dofadr[jring] : -1;
  const char* kShafts[2][2] = {{"prop_front", "prop_rear"}, {"ring", "carrier"}};
  p->dof_shaft[0] = p->dof_in;
  for (int k = 0; k < 2; k++) {
    const int j = mj_name2id(m, mjOBJ_JOINT, kShafts[jring >= 0][k]);
    p->dof_shaft[k + 1] = j >= 0 ? m->jnt_dofadr[j] : -1;
  }
  p->act_throttle = p->act_uhept = p->act_steer = p->act_speed = p->act_power = p->act_torque = p->act_vstar = -1;
  p->act_tv[0] = p->act_tv[1] = -1;
  for (int a = 0; a < m->nu; a++) {
    if (m->actuator_plugin[a] != instance) continue;
    const char* an = mj_id2name(m, mjOBJ_ACTUATOR, a);
    if (an && strcmp(an, "throttle") == 0) p->act_throttle = a;
    else if (an && strcmp(an, "u_hept") == 0) p->act_uhept = a;
    else if (an && strcmp(an, "steer") == 0) p->act_steer = a;
    else if (an && strcmp(an, "speed") == 0) p->act_speed = a;
    else if (an && strcmp(an, "power") == 0) p->act_power = a;
    else if (an && strcmp(an, "torque") == 0) p->act_torque = a;
    else if (an && strcmp(an, "v_star") == 0) p->act_vstar = a;
    else if (an && strcmp(an, "tv_left") == 0) p->act_tv[0] = a;
    else if (an && strcmp(an, "tv_right") == 0) p->act_tv[1] = a;
    else return fail(p, "its actuators are named throttle, speed, power, torque, v_star, tv_left, tv_right, u_hept "
                     "and steer, not ",
                     an ? an : "(unnamed)");
  }
  // the scene carries one drive: throttle (drive 0), speed (1: the driver), power (2: the
  // driver's launch, then the power command) or torque (3: T_in, lane keeping's instants)
  const double dv = P->drive[0];
  if (dv != 0.0 && dv != 1.0 && dv != 2.0 && dv != 3.0) return fail(p, "hemob_params: drive is 0, 1, 2 or 3", 0);
  p->drive = (int)dv;
  static const char* kDrive[4] = {"drive 0 needs the drive actuator throttle alone",
                                  "drive 1 needs the drive actuator speed alone",
                                  "drive 2 needs the drive actuator power alone",
                                  "drive 3 needs the drive actuator torque alone"};
  const int have[4] = {p->act_throttle >= 0, p->act_speed >= 0, p->act_power >= 0, p->act_torque >= 0};
  if (!have[p->drive] || have[0] + have[1] + have[2] + have[3] != 1)
    return fail(p, "hemob_params ", kDrive[p->drive]);
  if (p->drive != 0 && !(P->ctrl_steps[0] >= 1)) return fail(p, "hemob_params: ctrl_steps < 1", 0);
  if (p->act_vstar >= 0 && p->drive != 1 && p->drive != 2)
    return fail(p, "the actuator v_star (V*(t)) is the driver's: drive 1 or 2", 0);
  const int lk = p->drive != 0 && P->lk_steer[0] != 0.0;
  if (lk && p->act_steer >= 0) return fail(p, "lane keeping steers (lk_steer 1): no actuator \"steer\"", 0);
  p->route_adr = -1;
  p->path_n = 2;
  if (P->route[0] != 0.0) {
    const int nr = mj_name2id(m, mjOBJ_NUMERIC, "hemob_route");
    if (nr < 0 || m->numeric_size[nr] < 12 || m->numeric_size[nr] % 6 != 0)
      return fail(p, "hemob_params route 1 needs <numeric name=\"hemob_route\"> of 2 or more rows of 6", 0);
    p->route_adr = m->numeric_adr[nr];
    p->path_n = m->numeric_size[nr] / 6;
  }
  const double kc = P->kctrl[0];
  if (kc != HM_KCTRL_NONE && kc != HM_KCTRL_OPTIMIZED && kc != HM_KCTRL_ADAPTIVE)
    return fail(p, "hemob_params: kctrl is 0, 1 or 2", 0);
  p->kctrl = (int)kc;
  if ((int)P->diff_code[2] == HM_DIFF_VECTORING && p->drive == 0)
    return fail(p, "hemob_params: torque vectoring's law runs at the driver's instants: drive 1, 2 or 3", 0);
  if ((p->act_tv[0] >= 0) != (p->act_tv[1] >= 0))
    return fail(p, "the vectoring clutches' commands are the actuators tv_left and tv_right: both or none", 0);
  if (p->act_tv[0] >= 0 && (int)P->diff_code[2] != HM_DIFF_VECTORING)
    return fail(p, "the actuators tv_left and tv_right command a torque-vectoring rear axle (diff_code 4)", 0);
  if (p->kctrl != HM_KCTRL_NONE) {
    if (p->drive == 0) return fail(p, "hemob_params: a u controller (kctrl) runs at the driver's instants: drive 1, 2 or 3", 0);
    if (p->act_uhept < 0) return fail(p, "a u controller (kctrl) drives the ring servo of the HE-PTU's actuator u_hept", 0);
    if (!(P->n_cand[0] >= 1 && P->n_cand[0] <= HM_MAX_CAND && P->n_cand[0] == (int)P->n_cand[0]))
      return fail(p, "hemob_params: n_cand is 1 to HM_MAX_CAND (64)", 0);
    if (!(P->qs_tau[0] > 0 && P->u_max[0] >= P->u_lock[0])) return fail(p, "hemob_params: qs_tau <= 0 or u_max < u_lock", 0);
  }
  if (p->act_uhept >= 0 && (p->dof_ring < 0 || m->actuator_trnid[2 * p->act_uhept] != jring))
    return fail(p, "u_hept acts on the HE-PTU's ring joint", 0);
  if (p->act_uhept >= 0 && P->brake_eddy[0] == 0.0 && !(m->dof_frictionloss[p->dof_ring] > 0))
    return fail(p, "the ideal ring brake needs the ring joint's frictionloss > 0 (its friction row)", 0);
  p->steer_dofs = p->act_steer >= 0 || lk;
  if (p->steer_dofs) {
    for (int i = 0; i < 2; i++) {
      const int j = id(m, mjOBJ_JOINT, "%s_steer", kCorners[i]);
      if (j < 0) return fail(p, "steer needs the steer joint of ", kCorners[i]);
      p->dof_steer[i] = m->jnt_dofadr[j];
      p->qpos_steer[i] = m->jnt_qposadr[j];
    }
    if (!(P->wheelbase[0] > P->track[0] * tan(P->steer_max[0]) * 0.5))
      return fail(p, "hemob_params: steer_max too large for Ackermann on this wheelbase and track", 0);
  }
  d->plugin_data[instance] = (uintptr_t)p;
  return 0;
}

static void destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void copy(mjData* dest, const mjModel* m, const mjData* src, int instance) {
  hm_instance* p = (hm_instance*)malloc(sizeof(hm_instance));
  memcpy(p, (const void*)src->plugin_data[instance], sizeof(hm_instance));
  dest->plugin_data[instance] = (uintptr_t)p;
}

static void reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  memset(plugin_state, 0, sizeof(hm_state));
  const int np = mj_name2id(m, mjOBJ_NUMERIC, "hemob_params");
  hm_state* st = (hm_state*)plugin_state;
  st->min_wmi[0] = st->min_vmi[0] = INFINITY;     // no step yet
  if (np >= 0 && m->numeric_size[np] == HM_NPARAMS) {
    const hm_params* P = (const hm_params*)(m->numeric_data + m->numeric_adr[np]);
    st->u_ref[0] = P->u_lock[0];
    st->gov_i[0] = P->gov_i0[0];
    // the u controller's start: its estimates' and covariances' reset values, the last
    // choice 1 (hemob's controllers' reset), the command u_lock as the servo's u_ref
    if (P->kctrl[0] != HM_KCTRL_NONE) {
      memcpy(st->theta, P->ka_theta0, sizeof(st->theta));
      memcpy(st->pcov, P->ka_pcov0, sizeof(st->pcov));
      st->ulast[0] = 1.0;
      st->ucmd[0] = P->u_lock[0];
    }
  }
}

static void compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  hm_instance* p = (hm_instance*)d->plugin_data[instance];
  const hm_state* st = (const hm_state*)(d->plugin_state + m->plugin_stateadr[instance]);
  if (capability_bit & mjPLUGIN_PASSIVE) {
    // the first of a step's stages (MuJoCo calls PASSIVE before ACTUATOR and SENSOR): the
    // scratch state starts as plugin_state, and each stage changes only what it computes
    p->next = *st;
    stage_instant(m, d, p, st);
    stage_tires(m, d, p, st);
    stage_steer(m, d, p);
  }
  if (capability_bit & mjPLUGIN_ACTUATOR) {
    stage_drive(m, d, p, st);
    stage_diffs(m, d, p, st);
    if (p->act_steer >= 0) d->actuator_force[p->act_steer] = 0.0;   // its torques are passive forces
    if (p->act_vstar >= 0) d->actuator_force[p->act_vstar] = 0.0;   // a command, no force
    for (int j = 0; j < 2; j++)
      if (p->act_tv[j] >= 0) d->actuator_force[p->act_tv[j]] = 0.0;  // commands, no force
  }
  if (capability_bit & mjPLUGIN_SENSOR) stage_outputs(m, d, p, instance);
}

static void advance(const mjModel* m, mjData* d, int instance) {
  hm_instance* p = (hm_instance*)d->plugin_data[instance];
  hm_state* st = (hm_state*)(d->plugin_state + m->plugin_stateadr[instance]);
  const double dt = m->opt.timestep;
  const hm_params* P = params(m, p);
  hm_state n = p->next;
  wheel_torques(d, p);      // also where sensors are disabled
  diff_readback(m, d, p);
  brake_torque(d, p);
  // the work of the step, with midpoint speeds
  n.e_in[0] = st->e_in[0] + p->out.t_in[0] * (0.5 * (d->qvel[p->dof_in] + p->qvel_in)) * dt;
  n.e_brake[0] = st->e_brake[0];
  if (p->act_uhept >= 0)
    n.e_brake[0] += fabs(p->out.t_brake[0] * (0.5 * (d->qvel[p->dof_ring] + p->qvel_ring))) * dt;
  double ew = 0;
  for (int i = 0; i < 4; i++) ew += p->out.torque[i] * (0.5 * (d->qvel[p->dof_spin[i]] + p->qvel_spin[i]));
  n.e_wheels[0] = st->e_wheels[0] + ew * dt;
  double ed = 0;
  for (int k = 0; k < 3; k++) {
    n.diff_tin[k] = p->out.diff_tin[k];     // the next step's friction limits
    if (p->diff_dof[k][0] < 0) continue;
    const int a = p->diff_dof[k][0], b = p->diff_dof[k][1];
    if ((int)P->diff_code[k] == HM_DIFF_VECTORING) {   // the clutches' slip work
      const double w_od = p->tv_od * 0.5 * (d->qvel[p->tv_prop] + p->qvel_tvprop);
      const double wa = 0.5 * (d->qvel[a] + p->qvel_diff[k][0]), wb = 0.5 * (d->qvel[b] + p->qvel_diff[k][1]);
      ed += (fabs(p->out.tv_f[0] * (w_od - wa)) + fabs(p->out.tv_f[1] * (w_od - wb))) * dt;
      continue;
    }
    const double dw = 0.5 * (d->qvel[a] + p->qvel_diff[k][0]) - 0.5 * (d->qvel[b] + p->qvel_diff[k][1]);
    ed += fabs(0.5 * p->out.diff_dt[k] * dw) * dt;
  }
  n.e_diff[0] = st->e_diff[0] + ed;
  // the run's sum of eta_vmp and, over the steps ending at t >= mean_from (the time after
  // the step), its minima of the WMI (the 4 wheels' min(min(a, b), min(c, d)), each min as
  // Python's: b if b < a else a) and of
  // the VMI: a NaN never replaces them (min(S, NaN) is S)
  if (isfinite(p->out.eta_vmp[0])) n.eta_sum[0] = st->eta_sum[0] + p->out.eta_vmp[0];
  if (d->time >= P->mean_from[0]) {
    const double* w = p->out.wmi;
    const double wmin = hm_min(hm_min(w[0], w[1]), hm_min(w[2], w[3]));
    if (wmin < st->min_wmi[0]) n.min_wmi[0] = wmin;
    if (p->out.vmi[0] < st->min_vmi[0]) n.min_vmi[0] = p->out.vmi[0];
  }
  // each wheel's Brixius Bn weighted by its load over the steps it is loaded on cone-index soil
  // (the summary's mean: Bn grows without bound as the load falls, so a wheel's few nearly
  // unloaded steps over a bump would dominate a plain mean)
  for (int i = 0; i < 4; i++)
    if (p->out.bn[i] > 0.0) {
      n.bn_wsum[i] = st->bn_wsum[i] + p->out.bn[i] * p->out.r_z[i];
      n.bn_load[i] = st->bn_load[i] + p->out.r_z[i];
    }
  n.steps[0] = st->steps[0] + 1.0;
  *st = n;
}

// ---------------------------------------------------------------- layout, for Python
#define HM_NAME(name, n, doc) #name ":" #n ","
static const char* kLayouts[3] = {HM_PARAMS(HM_NAME), HM_STATE(HM_NAME), HM_OUT(HM_NAME)};
#undef HM_NAME
const char* hm_layout(int which) { return which >= 0 && which < 3 ? kLayouts[which] : ""; }
int hm_layout_version(void) { return HM_LAYOUT_VERSION; }

mjPLUGIN_LIB_INIT(hemob_vehicle) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = "hemob.vehicle";
  plugin.capabilityflags = mjPLUGIN_ACTUATOR | mjPLUGIN_PASSIVE | mjPLUGIN_SENSOR;
  plugin.nattribute = 0;
  plugin.attributes = NULL;
  plugin.nstate = nstate;
  plugin.nsensordata = nsensordata;
  plugin.needstage = mjSTAGE_ACC;
  plugin.init = init;
  plugin.destroy = destroy;
  plugin.copy = copy;
  plugin.reset = reset;
  plugin.compute = compute;
  plugin.advance = advance;
  mjp_registerPlugin(&plugin);
}
