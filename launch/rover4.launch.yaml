# A four-wheel rover: four simulator/estimator pairs under /fl /fr /rl /rr (CONTRACT.md
# "Several wheels"), each wheel with its own load and slip; /diagnostics is shared, one
# status per wheel (terra_ros/fl/estimator ...).
#   terra-ros launch rover4 [fl_slip:=0.25] [rr_load_N:=10.0] [--print]
#   ros2 launch terra_ros rover4.launch.yaml      (where ros2 launch is installed)
launch:
- arg: {name: prior_kphi_prime, default: "0.0", description: "declared k'phi prior of every wheel (0: the preset's)"}
- arg: {name: rate_factor, default: "1.0", description: "simulated seconds per wall-clock second"}
- arg: {name: publish_clock, default: "false", description: "each simulator publishes its stamps from 0; use only with one clock source"}
- arg: {name: fl_load_N, default: "18.0", description: "normal load of wheel fl [N]"}
- arg: {name: fl_slip, default: "0.2", description: "slip ratio of wheel fl"}
- arg: {name: fr_load_N, default: "16.0", description: "normal load of wheel fr [N]"}
- arg: {name: fr_slip, default: "0.3", description: "slip ratio of wheel fr"}
- arg: {name: rl_load_N, default: "14.0", description: "normal load of wheel rl [N]"}
- arg: {name: rl_slip, default: "0.4", description: "slip ratio of wheel rl"}
- arg: {name: rr_load_N, default: "12.0", description: "normal load of wheel rr [N]"}
- arg: {name: rr_slip, default: "0.5", description: "slip ratio of wheel rr"}
- group:
  - push_ros_namespace: {namespace: fl}
  - node:
      pkg: terra_ros
      exec: wheel_sim
      name: wheel_sim
      param:
      - from: $(find-pkg-share terra_ros)/config/wheel_sim.yaml
      - {name: load_N, value: $(var fl_load_N)}
      - {name: slip, value: $(var fl_slip)}
      - {name: seed, value: 1}
      - {name: prior_kphi_prime, value: $(var prior_kphi_prime)}
      - {name: rate_factor, value: $(var rate_factor)}
      - {name: publish_clock, value: $(var publish_clock)}
  - node:
      pkg: terra_ros
      exec: estimator
      name: estimator
      param:
      - from: $(find-pkg-share terra_ros)/config/estimator_node.yaml
      - {name: use_sim_time, value: $(var publish_clock)}
- group:
  - push_ros_namespace: {namespace: fr}
  - node:
      pkg: terra_ros
      exec: wheel_sim
      name: wheel_sim
      param:
      - from: $(find-pkg-share terra_ros)/config/wheel_sim.yaml
      - {name: load_N, value: $(var fr_load_N)}
      - {name: slip, value: $(var fr_slip)}
      - {name: seed, value: 2}
      - {name: prior_kphi_prime, value: $(var prior_kphi_prime)}
      - {name: rate_factor, value: $(var rate_factor)}
      - {name: publish_clock, value: $(var publish_clock)}
  - node:
      pkg: terra_ros
      exec: estimator
      name: estimator
      param:
      - from: $(find-pkg-share terra_ros)/config/estimator_node.yaml
      - {name: use_sim_time, value: $(var publish_clock)}
- group:
  - push_ros_namespace: {namespace: rl}
  - node:
      pkg: terra_ros
      exec: wheel_sim
      name: wheel_sim
      param:
      - from: $(find-pkg-share terra_ros)/config/wheel_sim.yaml
      - {name: load_N, value: $(var rl_load_N)}
      - {name: slip, value: $(var rl_slip)}
      - {name: seed, value: 3}
      - {name: prior_kphi_prime, value: $(var prior_kphi_prime)}
      - {name: rate_factor, value: $(var rate_factor)}
      - {name: publish_clock, value: $(var publish_clock)}
  - node:
      pkg: terra_ros
      exec: estimator
      name: estimator
      param:
      - from: $(find-pkg-share terra_ros)/config/estimator_node.yaml
      - {name: use_sim_time, value: $(var publish_clock)}
- group:
  - push_ros_namespace: {namespace: rr}
  - node:
      pkg: terra_ros
      exec: wheel_sim
      name: wheel_sim
      param:
      - from: $(find-pkg-share terra_ros)/config/wheel_sim.yaml
      - {name: load_N, value: $(var rr_load_N)}
      - {name: slip, value: $(var rr_slip)}
      - {name: seed, value: 4}
      - {name: prior_kphi_prime, value: $(var prior_kphi_prime)}
      - {name: rate_factor, value: $(var rate_factor)}
      - {name: publish_clock, value: $(var publish_clock)}
  - node:
      pkg: terra_ros
      exec: estimator
      name: estimator
      param:
      - from: $(find-pkg-share terra_ros)/config/estimator_node.yaml
      - {name: use_sim_time, value: $(var publish_clock)}
