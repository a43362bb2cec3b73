# Smooth rigid wheel on dry sand: thesis Tables 4.1 (testbed) and 4.2 (model).
# eta is the 15 N value; for other loads pass the run's eta (ERRATA item 8: 48 N 0.5, 0.85 at slip 0.95;
# 64 N 0.6), e.g. `terra-ros sim --load 48 --eta 0.5` (scripts/reproduce_tables.py does this per run).
name: smooth_wheel
wheel: {radius_m: 0.1, width_m: 0.075, grousers: {count: 0, height_m: 0.0}}
soil: {phi_deg: 28.0, K_m: 0.036, kphi_prime: 80.0, n: 1.0, gamma_N_per_m3: 13734.0, c_Pa: 0.0, kc_prime: 0.0}
contact: {eta: 0.85, b0: 0.4, b1: 0.2}
dynamic: {ka_prime: 2.0, kg_prime: 0.0, dgamma_ratio: 0.1, phase_rad: 0.0, frequency_law: thesis,
          ripple_wavenumber_rad_per_m: 403.3, clip_negative_stress: false}
# moving mass: not published (ERRATA 7); 15 kg chosen, see README.
rig: {normal_load_N: 15.0, moving_mass_kg: 15.0, damping_Ns_per_m: 800.0, initial_sinkage_m: 0.002}
run: {slip: 0.25, wheel_speed_rad_s: 0.91, sample_rate_Hz: 1000.0, duration_s: 10.0}
sensor: {enabled: false, sinkage_noise_m: 2.0e-5, drawbar_pull_noise_N: 0.2, normal_force_noise_N: 0.5,
         torque_noise_Nm: 0.02, filter_enabled: true, filter_cutoff_Hz: 5.0, filter_order: 2}
