# Augmented model: the effects found in the thesis' published RMS measurements (issue 6).
# Written by `scripts/published_loop.py --fit-yaml` (grid fit on all 19 published operating
# points = 57 RMS cells of Tables 4.3/4.4/4.5/5.2/5.3, 5 Hz-filtered RMS, window 10-20 s of a
# 20 s run).  Mean |ln(model/measured)| over those cells: thesis 0.901, augmented 0.473.
# Cross-validation and evidence: docs/published_loop.md.  Units are part of every entry.
effects:
  stress_fluctuation:
    # RMS of the random pressure, as a fraction of gamma * l_c (the scale of Eq. 4.21)
    rms_over_gamma_lc: {value: 0.5, unit: "1", fitted: true}
    # Gaussian correlation length along the rim path (r * wheel angle)
    correlation_length: {value: 0.002, unit: m, fitted: true}
    seed: 0
  guide_friction:
    # Coulomb friction of the vertical guide (linear bearings, counterbalance pulley)
    coulomb_force: {value: 3, unit: N, fitted: true}
    # tanh regularisation velocity: fixed (smoothness / RK4 stability at 1 kHz), not fitted
    regularisation_velocity: {value: 0.0003, unit: m/s, fitted: false}
  wheel_runout:
    # axle-to-rim-centre offset measured by CMM (thesis Section 2.3.4); not fitted
    eccentricity: {value: 4.2e-05, unit: m, fitted: false}
