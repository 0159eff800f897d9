// hemob's MuJoCo engine plugin: shared declarations.
//
// One plugin, "hemob.vehicle" (ACTUATOR | PASSIVE | SENSOR), carries the vehicle's per-step
// physics so that mj_step alone drives it. The code is split by concern:
//   tire.c       the tire's radial model and the slip traction law (Eq. 15)
//   terrain.c    bilinear queries of the float64 terrain maps (height, slope, mu_px, k, f_r)
//   driveline.c  the power unit (limits, power mode, governor), the HE-PTU ring brake and
//                the Torsen and clutch-pack differentials' friction limits
//   indices.c    the mobility indices of a state (WMI, VMI, eta_vmp, ...)
//   soil.c       the Bekker–Wong soil law (sinkage, ruts, shear) where a scenario sets a soil
//   cone.c       the cone-index soil law (Brixius's mobility number and traction relations)
//   driver.c     the built-in driver: V*(t), omega_0* = V*/r_a*^0, the force demand, the
//                lane keeping's Stanley steer and the route queries
//   controllers.c the built-in HE-PTU controllers' laws (quasi-static choice of u, the adaptive
//                estimator, the control instant) and the torque-vectoring law, called at
//                the driver's instants (kctrl; diff_code[2] 4)
//   vehicle.c    the plugin: registration, state, and the stages of a step
// Every law is a plain function of numbers, written op for op as the Python reference
// (hemob_mj/physics/*.py) so that the two agree to rounding (built with -ffp-contract=off).
#ifndef HEMOB_PLUGIN_H
#define HEMOB_PLUGIN_H

#include <mujoco/mujoco.h>

#if defined(_WIN32)
#define HM_API __declspec(dllexport)
#else
#define HM_API __attribute__((visibility("default")))
#endif

// ---------------------------------------------------------------- parameters
// A run's parameters: the model's <custom><numeric name="hemob_params">, read on every call
// (a sweep changes them between runs without recompiling). X(name, length, meaning).
#define HM_PARAMS(X)                                                                       \
  X(version, 1, "layout version of this list (HM_LAYOUT_VERSION)")                         \
  X(tire_r, 1, "m, unloaded tire radius")                                                  \
  X(tire_k, 1, "N/m, radial stiffness")                                                    \
  X(tire_c, 1, "N*s/m, radial damping")                                                    \
  X(r_w, 4, "m, rolling radius r_w^0 of FL FR RL RR")                                      \
  X(sigma, 1, "m, relaxation length")                                                      \
  X(v_eps, 1, "m/s, slip regularization speed")                                            \
  X(k_alpha, 1, "1/rad, lateral law's exponent")                                           \
  X(zeta, 1, "damping ratio of the slip modes at standstill")                              \
  X(j_spin, 1, "kg*m^2, spin inertia of a wheel")                                          \
  X(m_corner, 1, "kg, vehicle mass per wheel")                                             \
  X(drag, 1, "kg/m, 0.5*rho*CdA of the chassis")                                           \
  X(torque_max, 1, "N*m, power unit's torque limit")                                       \
  X(power_max, 1, "W, power unit's power limit")                                           \
  X(K, 1, "planetary ratio (ring/sun teeth)")                                              \
  X(u_lock, 1, "u_HE-PTU with the ring held")                                              \
  X(u_rate, 1, "1/s, slew rate of the u_HE-PTU command")                                   \
  X(servo_kp, 1, "N*m*s/rad, ring servo's proportional gain")                              \
  X(servo_ki, 1, "N*m/rad, ring servo's integral gain")                                    \
  X(brake_capacity, 1, "N*m, ring brake's capacity")                                       \
  X(brake_eddy, 1, "0: ideal brake (friction row), 1: eddy-current brake")                 \
  X(eddy_omega_c, 1, "rad/s, eddy brake's critical speed")                                 \
  X(eddy_tau, 1, "s, eddy brake's field lag")                                              \
  X(map_x0, 1, "m, terrain grid's first node x")                                           \
  X(map_dx, 1, "m, terrain grid's spacing in x")                                           \
  X(map_nx, 1, "terrain grid's nodes in x")                                                \
  X(map_y0, 1, "m, terrain grid's first node y")                                           \
  X(map_dy, 1, "m, terrain grid's spacing in y")                                           \
  X(map_ny, 1, "terrain grid's nodes in y")                                                \
  X(nsamp, 1, "height samples across the tread")                                           \
  X(mid, 1, "the sample (0-based) that reads mu_px, k and f_r")                            \
  X(offsets, 8, "m, the samples' lateral offsets from the wheel centre")                   \
  X(steer_kp, 1, "N*m/rad, the steer servo's stiffness (actuator steer)")                  \
  X(steer_max, 1, "rad, the front wheels' steer limit")                                    \
  X(wheelbase, 1, "m, for Ackermann steering")                                             \
  X(track, 1, "m, for Ackermann steering")                                                 \
  X(r_z_static, 1, "N, static wheel load (the WMI's unloaded threshold)")                  \
  X(u_fd, 1, "final drive ratio")                                                         \
  X(diff_code, 3, "center, front, rear: 0 open, 1 locked, 2 Torsen, 3 clutch-pack")         \
  X(diff_bias, 1, "Torsen bias ratio TBR")                                                 \
  X(diff_pre, 1, "N*m, clutch-pack preload")                                               \
  X(diff_ramp, 1, "clutch-pack share of the input torque")                                \
  X(map_planes, 1, "terrain maps' planes: 4, or 5 with the patches' and classes' soil rows") \
  X(soil, 1, "0: Eq. 15 everywhere; 1: the Bekker-Wong law somewhere (soil.c)")             \
  X(soil_tab, 48, "the soils (HM_MAX_SOILS): n, k_c, k_phi, c, phi (rad), K each")          \
  X(soil_course, 1, "the course's soil (its row of soil_tab); -1: Eq. 15")                  \
  X(soil_nseg, 1, "segments setting a soil")                                               \
  X(soil_seg, 128, "each (HM_MAX_SOIL_SEGMENTS): x0, x1 (m), side (0 both, 1 left y >= 0, 2 right), soil row") \
  X(soil_map, 1, "1: the maps' 5th plane holds each node's patch or class setting a soil (-1: none)") \
  X(soil_pat, 32, "the soil row of each patch, then each class, that sets a soil")          \
  X(tire_b, 1, "m, tire width")                                                            \
  X(tire_p, 1, "Pa, inflation + carcass pressure")                                         \
  X(rut_dx, 1, "m, a rut cell along x")                                                     \
  X(soil_law, 8, "each soil row's law: 0 Bekker-Wong (soil_tab), 1 cone-index, fine-grained (cone.c)") \
  X(soil_ci, 8, "Pa, each cone-index row's cone index CI (0 on Bekker-Wong rows)")         \
  X(tire_h, 1, "m, the tire's section height h (the cone-index law's Bn)")                  \
  /* the built-in driver (driver.c): the speed actuator, the governor, lane keeping */     \
  X(drive, 1, "the drive actuator: 0 throttle (power mode), 1 speed (the driver), 2 power, 3 torque") \
  X(ctrl_steps, 1, "physics steps a control period (the driver's instants)")               \
  X(ctrl_dt, 1, "s, the control period")                                                   \
  X(gov_kp, 1, "N*m*s/rad, the speed governor's proportional gain")                        \
  X(gov_ki, 1, "N*m/rad, its integral gain")                                               \
  X(gov_i0, 1, "its integral at reset (a rolling start's holding torque / gov_ki)")        \
  X(ramp, 1, "s, V* ramps from v0 to the speed command over this time from t = 0")         \
  X(v0, 1, "m/s, V* at t = 0 (the scenario's start_speed)")                                \
  X(mass, 1, "kg, the vehicle's mass (the force demand)")                                  \
  X(lk_steer, 1, "1: lane keeping steers the front wheels (the Ackermann stage); 0: not")  \
  X(lk_a, 1, "m, lane keeping's lead, chassis point to front axle")                        \
  X(lk_max, 1, "rad, its steer limit")                                                     \
  X(lk_ke, 1, "its Stanley gain k_e")                                                      \
  X(lk_kr, 1, "s, its yaw-rate gain k_r")                                                  \
  X(lk_vs, 1, "m/s, its softening speed")                                                  \
  X(route, 1, "1: the path is <numeric name=\"hemob_route\"> (a route table, 6 per row); 0: y = 0") \
  X(launch_speed, 1, "m/s, the power drive's launch: V* ramps to it over ramp (drive 2)")     \
  /* the built-in HE-PTU controllers (controllers.c) at the driver's instants */             \
  X(kctrl, 1, "u controller: 0 none (the u_hept actuator), 1 optimized, 2 adaptive (HM_KCTRL_*)") \
  X(qs_tau, 1, "s, the force demand's low-pass filter")                                     \
  X(qs_iter, 1, "torque split iterations (0: safeguarded Newton)")                          \
  X(qs_power, 1, "1: the power objective (least slip + brake loss); 0: the largest eta_vmp") \
  X(qs_bw, 1, "the brake loss's weight (power objective)")                                  \
  X(qs_margin, 1, "the WMI margin the chosen candidate keeps")                              \
  X(u_max, 1, "the command's upper clip (its lower: u_lock)")                               \
  X(ka_lam, 1, "the adaptive estimator's forgetting factor")                                \
  X(ka_smin, 1, "its slip threshold")                                                       \
  X(ka_noise2, 1, "N^2, its measurement noise squared")                                     \
  X(ka_theta0, 8, "its estimates at reset: mu_px, k of FL FR RL RR")                        \
  X(ka_pcov0, 16, "their 2x2 covariances at reset (raveled, per wheel)")                   \
  X(n_cand, 1, "candidate ratios (at most HM_MAX_CAND)")                                    \
  X(cand, 64, "the candidate ratios u (HM_MAX_CAND)")                                       \
  /* the torque-vectoring rear axle's controller (SlipYawVectoring) at the driver's instants */ \
  X(tv_kslip, 1, "N*m per rad/s of the rear wheels' speed difference beyond the band")     \
  X(tv_band, 1, "rad/s, its dead band")                                                     \
  X(tv_kyaw, 1, "N*m per rad/s of yaw-rate error")                                          \
  X(tv_cap, 1, "N*m, each clutch's capacity (the law's clip, and the tv_left/tv_right commands')") \
  X(tv_wb, 1, "m, the wheelbase of its yaw-rate reference")                                \
  /* the running minima of the summary (advance) */                                        \
  X(mean_from, 1, "s, the minima min_wmi, min_vmi are taken over the steps ending at t >= mean_from (MEAN_FROM)")

// ---------------------------------------------------------------- state
// Everything that evolves: plugin_state, changed only in `advance` (mj_forward is
// side-effect free). X(name, length, meaning).
#define HM_STATE(X)                                                                        \
  X(slip, 4, "relaxed longitudinal slip s of FL FR RL RR")                                 \
  X(tan_a, 4, "relaxed tan(alpha)")                                                        \
  X(u_ref, 1, "slewed u_HE-PTU command")                                                   \
  X(brake_i, 1, "ring servo's integral")                                                   \
  X(brake_field, 1, "eddy brake's field")                                                  \
  X(e_in, 1, "J, work of the power unit")                                                  \
  X(e_brake, 1, "J, work dissipated by the ring brake")                                    \
  X(e_wheels, 1, "J, work of the driveline on the wheels")                                 \
  X(steps, 1, "physics steps taken")                                                       \
  X(diff_tin, 3, "N*m, each differential's input torque of the step before (its friction)") \
  X(e_diff, 1, "J, work dissipated by the differentials' friction")                       \
  X(rut, 384, "the front wheels' ruts along x, a ring of HM_NRUT cells (depth, cell, y) per track") \
  X(zground, 4, "m, depth below the original surface of the ground under each wheel (0 on hard ground)") \
  X(zslope, 4, "the slope z/l of each wheel's last step on soil (its ramp)")                \
  /* the built-in driver (driver.c) */                                                     \
  X(gov_i, 1, "the speed governor's integral")                                             \
  X(w0_cmd, 1, "rad/s, the driver's omega_0* (held between instants)")                     \
  X(steer_cmd, 1, "rad, lane keeping's steer (held between instants)")                     \
  X(instants, 1, "the driver's control instants run (0: none, no V* or V_x before)")       \
  X(v_star, 1, "m/s, V* at the last instant")                                              \
  X(vx_prev, 1, "m/s, chassis V_x at the last instant")                                    \
  X(f_demand, 1, "N, the force demand of the last instant (Eq. 1)")                        \
  X(lk_idx, 1, "lane keeping's path segment")                                              \
  X(route_idx, 1, "the chassis point's route segment")                                     \
  X(s_route, 1, "m, its arc length along the route")                                       \
  X(e_y, 1, "m, its cross-track error (left +)")                                           \
  X(m_set, 1, "1: the m_ fields are the step before's (0: an instant measures the state)") \
  X(m_xy, 2, "m, the chassis point x, y of the step before (the driver's measurements)")   \
  X(m_yaw, 1, "rad, its yaw")                                                              \
  X(m_vx, 1, "m/s, its V_x")                                                               \
  X(m_yaw_rate, 1, "rad/s, its yaw rate")                                                  \
  X(m_ras, 1, "m, its r_a*^0")                                                             \
  X(m_fx, 4, "N, its traction forces F_x")                                                 \
  /* the built-in HE-PTU controllers (controllers.c) */                                    \
  X(theta, 8, "the adaptive estimates mu_px, k of FL FR RL RR")                             \
  X(pcov, 16, "their 2x2 covariances (raveled, per wheel)")                                 \
  X(demand, 1, "N, the filtered force demand")                                              \
  X(dset, 1, "1: demand holds a value (0: the next instant sets it)")                       \
  X(ulast, 1, "the candidate last chosen (u_choice)")                                       \
  X(ucmd, 1, "the u command of the last instant (held between instants)")                   \
  X(m_rz, 4, "N, the step before's normal forces R_z (the controller's measurements)")      \
  X(m_mu, 4, "its mu_px under each wheel")                                                  \
  X(m_k, 4, "its k under each wheel")                                                       \
  X(m_wpos, 8, "m, its wheel centres' x, y (the oracle's query points)")                   \
  /* the torque-vectoring rear axle's controller */                                        \
  X(tv_cmd, 2, "N*m, its clutch torques left, right (held between instants)")               \
  X(m_omega, 4, "rad/s, the step before's wheel spins (its measurements)")                  \
  /* the run's running minima and sum (the summary's; S_MINWMI, S_MINVMI, S_ETASUM) */      \
  X(min_wmi, 1, "the smallest WMI of the 4 wheels over the steps ending at t >= mean_from (inf: none)") \
  X(min_vmi, 1, "the smallest VMI over the same steps (NaN ignored; inf: none)")           \
  X(eta_sum, 1, "the sum of eta_vmp over the steps where it is finite")                      \
  X(bn_wsum, 4, "the sum of each wheel's Brixius Bn times its load R_z (N) over the steps it is on cone-index soil and loaded") \
  X(bn_load, 4, "the sum of its load R_z (N) over those steps, per wheel")

// ---------------------------------------------------------------- outputs (the sensor)
// The plugin sensor "hemob" (sensordata, evaluated at the acceleration stage).
#define HM_OUT(X)                                                                          \
  X(f_x, 4, "N, traction force F_x of each wheel")                                         \
  X(f_y, 4, "N, lateral force F_y")                                                        \
  X(r_x, 4, "N, rolling resistance R_x (signed, along e_x)")                               \
  X(r_z, 4, "N, normal force R_z")                                                         \
  X(v_x, 4, "m/s, wheel centre's speed along its heading")                                 \
  X(omega, 4, "rad/s, wheel spin")                                                         \
  X(mu, 4, "mu_px under the wheel")                                                        \
  X(k, 4, "k under the wheel")                                                             \
  X(f_r, 4, "f_r under the wheel")                                                         \
  X(slip, 4, "relaxed slip after this step")                                               \
  X(torque, 4, "N*m, driveline torque on each wheel (gear equality's, +-half its axle lock's or friction's)")              \
  X(t_in, 1, "N*m, power unit torque")                                                     \
  X(omega0, 1, "rad/s, input shaft speed")                                                 \
  X(t_brake, 1, "N*m, ring brake torque (magnitude)")                                      \
  X(omega_ring, 1, "rad/s, ring speed")                                                    \
  X(u_ref, 1, "slewed u_HE-PTU command")                                                  \
  X(steer, 2, "rad, the Ackermann steer targets of FL and FR (actuator steer)")           \
  X(wmi, 4, "WMI of each wheel, Eq. 18")                                                   \
  X(vmi, 1, "VMI, Eq. 19")                                                                 \
  X(eta_vmp, 1, "eta_vmp, Eq. 23")                                                         \
  X(s_delta_a, 1, "generalized slip s_delta_a, Eq. 2")                                     \
  X(r_a0, 1, "m, generalized rolling radius r_a^0, Eq. 11")                                \
  X(r_a_star0, 1, "m, r_a*^0, Eq. 21")                                                     \
  X(v_a, 1, "m/s, theoretical velocity V_a, Eq. 4")                                        \
  X(v_a_star, 1, "m/s, V_a*, Eq. 22")                                                      \
  X(m_h, 2, "kinematic discrepancy m_H of the front and rear axle, Eq. 8")                 \
  X(k_a, 2, "N, axle stiffness K_a front and rear, Eqs. 9, 15")                            \
  X(u_meas, 1, "measured u_HE-PTU (1 without an HE-PTU)")                                  \
  X(v_x_chassis, 1, "m/s, chassis speed along its heading")                                \
  X(diff_dt, 3, "N*m, each differential's torque difference T_a - T_b (center, front, rear)") \
  X(diff_dw, 3, "rad/s, its outputs' speed difference omega_a - omega_b")                  \
  X(diff_p, 3, "W, the power its friction dissipates")                                     \
  X(diff_tin, 3, "N*m, its input torque (its gear equality's force on the outputs)")       \
  X(p_shaft, 1, "W, the shafts' power sum J*omega*alpha: input shaft, then ring and carrier (HE-PTU) or the two props") \
  X(sinkage, 4, "m, sinkage below the surface the wheel meets (Bekker-Wong; 0 on Eq. 15)")  \
  X(r_c, 4, "N, compaction resistance (Bekker-Wong; 0 on Eq. 15)")                          \
  X(bn, 4, "Brixius mobility number Bn of each wheel (cone-index soil, loaded; 0 elsewhere)") \
  X(t_hyst, 4, "N*m, the tire's hysteresis torque on the wheel's spin (cone-index soil; 0 elsewhere)") \
  /* the built-in driver (driver.c) */                                                     \
  X(omega0_cmd, 1, "rad/s, the driver's omega_0* this step")                               \
  X(v_star, 1, "m/s, V* of the last instant")                                              \
  X(steer_cmd, 1, "rad, lane keeping's steer this step")                                   \
  X(f_demand, 1, "N, the force demand of the last instant")                                \
  X(s_route, 1, "m, the chassis point's arc length along the route")                       \
  X(e_y, 1, "m, its cross-track error (left +)")                                          \
  /* the built-in HE-PTU controllers (controllers.c) */                                    \
  X(u_cmd, 1, "the u command the ring servo follows (the controller's, or the u_hept actuator's)") \
  X(mu_hat, 4, "the adaptive estimates of mu_px (0 with the optimized controller)")        \
  X(k_hat, 4, "the adaptive estimates of k")                                                \
  X(u_choice, 1, "the candidate last chosen (before the clip to [u_lock, u_max])")          \
  /* the torque-vectoring rear axle */                                                     \
  X(tv_cmd, 2, "N*m, its clutches' commanded torques left, right (their friction rows' bounds)") \
  X(tv_f, 2, "N*m, its clutches' friction forces left, right (each wheel driven by -F)")

#define HM_LAYOUT_VERSION 9

#define HM_FIELD(name, n, doc) double name[n];
typedef struct { HM_PARAMS(HM_FIELD) } hm_params;
typedef struct { HM_STATE(HM_FIELD) } hm_state;
typedef struct { HM_OUT(HM_FIELD) } hm_out;
#undef HM_FIELD

#define HM_NSTATE ((int)(sizeof(hm_state) / sizeof(double)))
#define HM_NPARAMS ((int)(sizeof(hm_params) / sizeof(double)))
#define HM_NOUT ((int)(sizeof(hm_out) / sizeof(double)))
#define HM_MAXSAMP 8
// the Bekker–Wong law's sizes (hemob_mj/physics/soil_law.py: MAX_SOILS, MAX_SOIL_SEGMENTS, NRUT,
// RUT_FIELDS, RUT_Y_HALF); the lists above spell their products out (soil.c checks them)
#define HM_MAX_SOILS 8
#define HM_MAX_SOIL_SEGMENTS 32
#define HM_NRUT 64
#define HM_RUT_FIELDS 3
#define HM_RUT_Y_HALF 0.5

// ---------------------------------------------------------------- laws (exported for tests)
typedef struct { double s, tan_a, f_x, f_y, r_x; } hm_wheel;
HM_API double hm_sign(double x);
HM_API double hm_traction(double s, double mu, double r_z, double k);
HM_API double hm_normal_force(double defl, double rate, double stiffness, double damping);
HM_API void hm_wheel_step(double s, double tan_a, double omega, double r_w, double v_x, double v_y,
                          double r_z, double mu, double k, double f_r, double sigma, double v_eps,
                          double k_alpha, double zeta, double j_spin, double m_corner, double dt,
                          hm_wheel* out);

// terrain: maps are 4 planes of ny*nx nodes (h, mu_px, k, f_r), row-major in y (a 5th: the soil
// patches' and classes' index, read by hm_soil_row)
typedef struct { double x0, dx, y0, dy; int nx, ny; const double* maps; } hm_grid;
HM_API void hm_sample_point(const double* maps, double px, double py, double x0, double dx, int nx,
                            double y0, double dy, int ny, double out[6]);
HM_API void hm_sample_height_point(const double* maps, double px, double py, double x0, double dx,
                                   int nx, double y0, double dy, int ny, double out[3]);

// driveline
#define HM_OMEGA_MIN 2.0
typedef struct { double integral, field, target, t_cmd, frictionloss, torque; } hm_brake;
HM_API double hm_torque_limit(double torque, double omega0, double torque_max, double power_max);
HM_API double hm_power_torque(double power_cmd, double omega0, double torque_max, double power_max);
HM_API double hm_power_capped(double torque, double power, double omega0);
HM_API void hm_governor_step(double integral, double omega0_cmd, double omega0, double dt, double kp,
                             double ki, double torque_max, double power_max, double out[2]);
HM_API double hm_ring_speed_for(double u, double omega0, double K, double u_lock);
HM_API double hm_kloss(double x);
#define HM_DIFF_OPEN 0
#define HM_DIFF_LOCKED 1
#define HM_DIFF_TORSEN 2
#define HM_DIFF_CLUTCH 3
#define HM_DIFF_VECTORING 4   // the rear axle: an open differential and two clutches from an over-driven shaft
HM_API double hm_diff_friction(int code, double t_in, double bias, double preload, double ramp);
HM_API void hm_brake_step(double integral, double field, double u_cmd, double omega0, double omega_ring,
                          double dt, double K, double u_lock, double kp, double ki, double capacity,
                          int eddy, double omega_c, double tau, hm_brake* out);

// indices
typedef struct {
  double wmi[4], vmi, k_a[2], r_a0, r_a_star0, m_h[2], v_a, v_a_star, s_delta_a, eta_vmp;
} hm_indices;
HM_API void hm_state_indices(const double f_x[4], const double mu_px[4], const double r_z[4],
                             const double k[4], const double r_w0[4], double r_z_static, double omega0,
                             double v_x, double u_hept, double u_fd, hm_indices* out);
HM_API double hm_u_measured(double omega0, double omega_fl, double omega_fr, double omega_ring,
                            double u_fd, double K, double u_lock, double u_ref);

// soil: the Bekker–Wong law (soil = n, k_c, k_phi, c, phi (rad), K); ruts: 2*HM_NRUT*HM_RUT_FIELDS
HM_API double hm_rigid_load(double z, double n, double k, double b, double d);
HM_API double hm_compaction(double z_from, double z_to, double n, double k, double b);
HM_API double hm_elastic_sinkage(double p_t, double n, double k);
HM_API double hm_slip_sinkage_factor(double s);
HM_API void hm_jh_shape(double x, double out[2]);
HM_API double hm_contact_length(double z, double r, double w, double b, double p_t);
HM_API void hm_contact(double d0, double rate, double k_t, double c_t, double z_rut, double f_s, double n,
                       double k, double b, double d, double p_t, double out[2]);
HM_API void hm_soil_contact(double s, double d0, double rate, double z_rut, const double soil[6], double b,
                            double r, double p_t, double k_t, double c_t, double out[2]);
HM_API double hm_descent_slope(double w, double z, double r, double b, double p_t);
HM_API void hm_ramp(double w, double z, double d0, double rate, double k_t, double c_t, double zeta, double dz,
                    double out[2]);
HM_API void hm_rut_write(double* rut, int track, double x, double y, double z, double dx);
HM_API double hm_rut_cell(const double* rut, int track, double cell, double y, double half_width);
HM_API double hm_rut_read(const double* rut, int track, double x, double y, double dx, double half_width);
HM_API void hm_soil_shear(double s, double tan_a, double omega, double r_w, double v_x, double v_y, double w,
                          double z, double z_rut, const double soil[6], double b, double r, double p_t,
                          double sigma, double v_eps, double zeta, double j_spin, double m_corner, double dt,
                          double out[10]);
// the vehicle's soil stage: the soil row under a wheel centre (-1: Eq. 15),
// the tread's travel in a step, the hard ground's depth under a wheel off the soil (into next),
// and a wheel's step on soil (its ruts and ground depth into next)
typedef struct { double s, tan_a, f_x, f_y, r_x, r_z, mu, k, f_r, sinkage, r_c; } hm_soil_wheel;
HM_API int hm_soil_row(const hm_params* P, const double* maps, double x, double y);
HM_API double hm_travel(double v_x, double omega, double r_w, double dt);
HM_API double hm_hard_ground(const hm_state* st, hm_state* next, int i, double v_x, double omega, double r_w,
                             double dt);
HM_API void hm_soil_tire(const hm_params* P, const hm_state* st, hm_state* next, int i, int row, double px,
                         double py, double defl, double rate, double omega, double r_w, double v_x, double v_y,
                         double dt, hm_soil_wheel* out);
// the cone-index law (cone.c; Brixius, ASAE 87-1622, 1987): the mobility number and a wheel's
// step on a cone-index row (W the radial model's R_z; no sinkage)
typedef struct { double s, tan_a, f_x, f_y, r_x, t_hyst, bn, mu, k, f_r; } hm_cone_wheel;
HM_API double hm_mobility_number(double ci, double b, double d, double w, double delta, double h);
HM_API void hm_cone_step(double s, double tan_a, double omega, double r_w, double v_x, double v_y, double r_z,
                         double delta, double ci, double b, double d, double h, double sigma, double v_eps,
                         double k_alpha, double zeta, double j_spin, double m_corner, double dt, hm_cone_wheel* out);
// the driver (a path: n rows of x, y, s, heading, curvature, planned speed)
HM_API double hm_target_speed(double t, double speed, double ramp, double v0);
HM_API void hm_driver_command(double v_star, double v_star_prev, int asks, double r_a_star0, double ctrl_dt,
                              double out[2]);
HM_API double hm_force_demand(const double f_x[4], double mass, double a_desired, double v_x, double v_x_prev,
                              double ctrl_dt);
HM_API void hm_project(const double* path, int n, int i0, double px, double py, double out[5]);
HM_API double hm_planned_speed(const double* path, int n, int i0, double s);
HM_API double hm_path_steer(const double* path, int n, double* state, double x, double y, double yaw,
                            double v_x, double yaw_rate, double lead_a, double max_angle, double k_e,
                            double k_r, double v_soft);

// controllers (controllers.c): the optimized HE-PTU controller's quasi-static choice of u among
// its candidate ratios (hemob_mj/physics/quasistatic.py), the adaptive one's estimator
// (controllers/adaptive.py) and the control instant that composes them.
// vehicle.c's stage_instant calls hm_ctrl_instant after the driver (kctrl 1 or 2).
#define HM_MAX_CAND 64          // candidate ratios at most (the run's P_CAND holds P_NCAND)
#define HM_KCTRL_NONE 0
#define HM_KCTRL_OPTIMIZED 1
#define HM_KCTRL_ADAPTIVE 2
typedef struct { double a_f, a_r, Tf_max, Tr_max, ras, g_f; } hm_qs_shared;
typedef struct { double x, g[4]; int known; } hm_qs_root;
typedef struct { int ok; double wmin, eta, p_slip, p_brake, Tf; } hm_qs_cand;
typedef struct { int any_feas, i_wmi, i_ok; double best_wmi, best; } hm_choice;
HM_API double hm_qs_slip(double f, double mu, double r_z, double k);
HM_API double hm_qs_g(double s, double r);
HM_API double hm_qs_axle_g(double T, const double r_z[4], const double mu[4], const double k[4],
                           const double r_w[4], int i0);
HM_API void hm_qs_setup(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                        double u_fd, double K, double u_lock, hm_qs_shared* out);
HM_API double hm_qs_wheel_dg(double T, double r_z, double mu, double k, double r);
HM_API void hm_qs_wheel_gdg(double T, double r_z, double mu, double k, double r, double out[2]);
HM_API double hm_qs_h(double tf, const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                      double f_total, double ub, double a_f, double a_r, double Tr_max);
HM_API void hm_qs_solve(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                        double f_total, double ub, int iterations, double a_f, double a_r, double Tf_max,
                        double Tr_max, double x0, hm_qs_root* out);
HM_API double hm_qs_split(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                          double f_total, double ub, int iterations, double a_f, double a_r, double Tf_max,
                          double Tr_max, double x0);
HM_API void hm_qs_candidate(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                            double f_total, double ub, double u_fd, double K, double u_lock, int iterations,
                            const hm_qs_shared* sh, double x0, hm_qs_cand* out);
HM_API double hm_qs_guess(const double* u, int b, double x1, double x2);
HM_API void hm_qs_heptu_batch(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                              double f_total, int n, const double* u, double u_fd, double K, double u_lock,
                              int iterations, int* feasible, double* min_wmi, double* eta, double* p_slip,
                              double* p_brake);
HM_API void hm_choice_init(hm_choice* c);
HM_API void hm_choice_step(int b, int ok, double wmin, double eta, double ps, double pb, int power,
                           double brake_weight, double margin, hm_choice* c);
HM_API double hm_choice_of(const double* u, const hm_choice* c);
HM_API double hm_choose_among(int n, const double* u, const int* feasible, const double* min_wmi,
                              const double* eta, const double* p_slip, const double* p_brake, int power,
                              double brake_weight, double margin);
HM_API double hm_qs_choose(const double r_z[4], const double mu[4], const double k[4], const double r_w[4],
                           double f_total, int n, const double* u, double u_fd, double K, double u_lock,
                           int iterations, int power, double brake_weight, double margin);
HM_API void hm_ka_estimate(double th[8], double cov[16], const double slip[4], const double f_x[4],
                           const double r_z[4], double lam, double s_min, double noise2);
// the control instant's numbers, named as the run's P, S and O fields (engine/kstate.py) they come from
typedef struct {
  double kind;                          // HM_KCTRL_OPTIMIZED or HM_KCTRL_ADAPTIVE (P_KCTRL)
  double soil;                          // 1: the oracle is the law at the wheel (P_SOIL)
  double ctrl_dt, qs_tau;               // s, control period and demand filter
  double r_w[4], u_fd, K, u_lock, u_max;
  double qs_iter, qs_power, qs_bw, qs_margin;   // split iterations (0 Newton), 1 power objective, brake weight, WMI margin
  double ka_lam, ka_smin, ka_noise2;    // the estimator's forgetting, slip threshold, noise^2
  double n_cand, u[HM_MAX_CAND];        // the candidate ratios
} hm_ctrl_params;
typedef struct {
  double theta[8], cov[16];             // S_THETA, S_PCOV: the adaptive estimates and covariances
  double demand, demand_set, u_last, u_cmd;   // S_DEMAND, S_DSET, S_ULAST, S_UCMD
} hm_ctrl_state;
typedef struct {
  double slip[4], f_x[4], r_z[4], mu[4], k[4], wpos[12];   // S_SLIP, O_FX, O_RZ, O_MU, O_K, O_WPOS
  double f_demand;                      // N, the force demand of the instant (S_FDEM)
} hm_ctrl_input;
// the torque-vectoring rear axle's SlipYawVectoring law (controllers/vectoring.py): the
// clutch torques (left, right) from the rear wheels' spins, V_x, the steer and the yaw rate
HM_API void hm_tv_law(double omega_rl, double omega_rr, double v_x, double steer, double yaw_rate, double k_slip,
                      double band, double k_yaw, double cap, double wheelbase, double out[2]);
HM_API double hm_ctrl_instant(const hm_ctrl_params* p, const hm_grid* grid, const hm_ctrl_input* in,
                              const hm_ctrl_state* st, hm_ctrl_state* next);

// layout, for Python: "name:length,name:length,..." of each list
HM_API const char* hm_layout(int which);   // 0 params, 1 state, 2 outputs
HM_API int hm_layout_version(void);

#endif
