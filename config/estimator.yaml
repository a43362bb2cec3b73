# Online estimator tuning: terra_ros.core.estimator.EstimatorParams (SI units, stds 1 sigma).
# Load with EstimatorParams.from_yaml(path); unknown keys and impossible values raise ConfigError.
# These are the built-in defaults; `terra-ros estimate BAG --params FILE` takes a modified copy.
estimator:
  update_rate_Hz: 25.0   # filter updates (samples are block-averaged)
  # priors around the declared soil_prior / declared dynamic model
  kphi_prior_rel_std: 0.5   # std of ln k'phi
  phi_prior_std_deg: 5.0
  K_prior_rel_std: 0.6   # std of ln K
  amplitude_prior_Pa: 0.0   # 0: from the declared dynamic model (Eq. 4.21/5.8)
  amplitude_prior_rel_std: 1.0   # std of each of p1, p2 relative to the prior A
  amplitude_floor_Pa: 100.0   # minimum prior std of p1, p2
  wavenumber_prior_rel_std: 0.05
  # process noise (random walks), per sqrt(second)
  q_kphi_rel: 0.003
  q_phi_deg: 0.02
  q_K_rel: 0.005
  q_amplitude_rel: 0.03   # on p1, p2 relative to the prior A
  q_wavenumber_rel: 0.001
  # measurement noise: white sensor noise per sample at the declared rate ...
  drawbar_pull_noise_N: 0.2
  normal_force_noise_N: 0.5
  torque_noise_Nm: 0.02
  # ... plus a model-error floor per filter update
  # (absolute floors, and a part proportional to the declared normal load W: forces
  # W * model_error_rel, torque W * r * model_error_rel)
  drawbar_pull_floor_N: 0.05
  normal_force_floor_N: 0.05
  torque_floor_Nm: 0.005
  model_error_rel: 0.005
  # slowly varying offsets of (DP, Fz, T) as states: prior std bias_rel * (W, W, W r),
  # random walk q_bias_rel of that per sqrt(s); 0 disables the three states
  bias_rel: 0.02
  q_bias_rel: 0.2
  reopen_bias_on_slip_change: false   # True: offsets belong to one slip
  # structural model error, added to the published stds (relative unless named _deg)
  kphi_std_floor_rel: 0.005
  phi_std_floor_deg: 1.0
  K_std_floor_rel: 0.1
  amplitude_std_floor_rel: 0.04
  omega_std_floor_rel: 0.003
  adaptive_noise: true   # scale R by the running NIS when it exceeds 1
  nis_time_constant_s: 2.0
  # observability handling
  held_fraction: 0.5   # posterior/prior std above this: "held at prior"
  slip_change_threshold: 0.03   # re-open omega/A when slip moves this much
  nis_gate: 30.0   # NIS above this down-weights the update
  # robustness / health
  reset_jump_s: 1.0   # a backwards stamp jump beyond this resets
  silence_s: 2.0   # no samples for this long -> WARN "no data"
  rejected_warn_window_s: 5.0   # WARN for this much data after a rejection
  nis_warn: 25.0   # running NIS per channel above this -> WARN
  noise_inflation_warn: 10.0   # adaptive R scale above this -> WARN
  max_noise_inflation: 30.0   # cap of the adaptive R scale
  reopen_nis: 4.0   # running NIS/channel above this widens the soil
  mismatch_sigma: 3.5   # a state this many prior stds away -> WARN
  # sigma points (Van der Merwe)
  alpha: 1.0
  beta: 2.0
  kappa: 0.0
  quadrature_nodes: 12
  ripple_gains_at_mean: true   # the ripple does not inform the soil (see _hx_batch)
  grouser_shape_harmonics: 4   # Fourier terms of the grouser amplitude modulation
