# ROS 2 parameters of the wheel_sim node (terra_ros.nodes.wheel_sim):
#   wheel_sim --ros-args --params-file config/wheel_sim.yaml
# This is a ROS params file, not a testbed preset: `config` names the preset.
# '/**' applies to any node name and namespace (-r __node:=sim1, -r __ns:=/fl).
/**:
  ros__parameters:
    config: smooth_wheel.yaml     # a path, or a name in share/terra_ros/config (or the repo's config/)
    load_N: 15.0                  # normal load W [N]; may change while running
    slip: 0.5                     # slip ratio i in [0, 1); may change while running
    eta: 0.85                     # rear sinkage ratio (ERRATA 8: 0.85 at 15 N)
    sensor_noise: true            # white sensor noise + the thesis' 5 Hz Butterworth (Eq. 2.4)
    seed: 0                       # seed of the sensor noise
    sample_rate_Hz: 1000.0        # the testbed's 1 kHz (thesis Section 2.3.1)
    rate_factor: 1.0              # simulated seconds per wall-clock second
    publish_clock: false          # true: publish /clock (stamps from 0), run consumers with use_sim_time
    batch_period_s: 0.02          # simulated block computed at a time [s] (20 samples at 1 kHz)
    publish_period_s: 0.001       # publishing tick [s]: 1 sample a tick at 1 kHz (a depth-5 best-effort queue keeps up)
    truth_period_s: 1.0           # simulated seconds between /sim/truth messages
    qos_depth: 2000               # history depth of the measurement publishers (reliable resend window)
    mute: ""                      # fault injection: comma-separated measurement topics not published
    prior_kphi_prime: 0.0         # declared soil_prior on /testbed/config; 0 = the preset's value
    prior_phi_deg: 0.0
    prior_K_m: 0.0
