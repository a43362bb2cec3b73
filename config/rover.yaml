# A small four-wheel rover on the thesis' soil (terra_ros.core.rover_config.RoverConfig).
# Wheels fl, fr, rl, rr: the thesis' 16 cm x 10 cm class wheel (r = 0.1 m, b = 0.075 m),
# each carrying about 16 N, like the single-wheel testbed's loads.
name: rover
body:
  mass_kg: 6.5                 # M
  wheelbase_m: 0.40            # L
  track_m: 0.35
  cg_height_m: 0.15            # h: load transfer h * sum(DP) / L
  cg_to_front_axle_m: 0.20     # a: static front share (L - a) / L
wheel: {radius_m: 0.1, width_m: 0.075, grousers: {count: 0, height_m: 0.0}}
soil:                          # the simulator's truth (an estimator reads soil_prior instead)
  phi_deg: 28.0
  K_m: 0.036
  kphi_prime: 80.0
  n: 1.0
  gamma_N_per_m3: 13734.0
  c_Pa: 0.0
  kc_prime: 0.0
soil_prior:                    # what an estimator declares (deliberately not the truth)
  phi_deg: 32.0
  K_m: 0.022
  kphi_prime: 56.0
  n: 1.0
  gamma_N_per_m3: 13734.0
contact: {eta: 0.85, b0: 0.4, b1: 0.2}
dynamic: {ka_prime: 2.0, kg_prime: 0.0, dgamma_ratio: 0.1, frequency_law: thesis}
corner:
  damping_Ns_per_m: 60.0       # c of m_c z'' = N - Fz - c z', m_c = M / 4
  initial_sinkage_m: 0.0       # 0: start at the static sinkage
drive:
  wheel_speed_rad_s: 0.91      # commanded front wheel speed
  rear_speed_ratio: 1.0        # rear command / front command (an axle split)
  grade_deg: 0.0               # uphill grade: what the wheels pull against
  initial_slip: 0.3
soil_change:
  enabled: false
  at_distance_m: 0.5           # distance travelled when the soil changes under all wheels
  soil: {kphi_prime: 50.0}     # keys not given keep the soil's values
sensors:
  joint_rate_Hz: 100.0
  odom_rate_Hz: 30.0
  imu_rate_Hz: 200.0
  sinkage_rate_Hz: 10.0
  torque_noise_Nm: 0.02
  wheel_speed_noise_rad_s: 0.005
  odom_speed_noise_m_s: 0.003
  imu_accel_noise_m_s2: 0.05
  sinkage_noise_m: 0.0003
sim_step_s: 0.002
