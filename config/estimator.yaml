# Online estimator tuning (terra_ros.core.estimator.EstimatorParams); SI units, stds 1 sigma.
# Loaded with EstimatorParams.from_yaml(); unknown keys and impossible values are a ConfigError.
estimator:
  update_rate_Hz: 50.0
  kphi_prior_rel_std: 0.5
  phi_prior_std_deg: 5.0
  K_prior_rel_std: 0.6
  amplitude_prior_Pa: 0.0
  amplitude_prior_rel_std: 1.0
  amplitude_floor_Pa: 100.0
  wavenumber_prior_rel_std: 0.05
  q_kphi_rel: 0.003
  q_phi_deg: 0.02
  q_K_rel: 0.005
  q_amplitude_rel: 0.03
  q_wavenumber_rel: 0.001
  drawbar_pull_noise_N: 0.2
  normal_force_noise_N: 0.5
  torque_noise_Nm: 0.02
  drawbar_pull_floor_N: 0.02
  normal_force_floor_N: 0.05
  torque_floor_Nm: 0.002
  adaptive_noise: true
  nis_time_constant_s: 2.0
  hold_unobservable: true
  excitation_slip_span: 0.15
  slip_change_threshold: 0.03
  reset_jump_s: 1.0
  silence_s: 2.0
  rejected_warn_window_s: 5.0
  nis_warn: 25.0
  alpha: 0.5
  beta: 2.0
  kappa: 0.0
  quadrature_nodes: 12
