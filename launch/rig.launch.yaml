# The single-wheel rig: the virtual testbed and the online estimator (one wheel).
#   terra-ros launch rig [slip:=0.3] [load_N:=20.0] [namespace:=/w1] [--print]
#   ros2 launch terra_ros rig.launch.yaml slip:=0.3      (where ros2 launch is installed)
launch:
- arg: {name: namespace, default: "/", description: "namespace of the wheel's topics and nodes"}
- arg: {name: slip, default: "0.5", description: "slip ratio i in [0, 1)"}
- arg: {name: load_N, default: "15.0", description: "normal load W [N]"}
- arg: {name: seed, default: "0", description: "seed of the sensor noise"}
- arg: {name: prior_kphi_prime, default: "0.0", description: "declared k'phi prior (0: the preset's)"}
- arg: {name: rate_factor, default: "1.0", description: "simulated seconds per wall-clock second"}
- arg: {name: publish_clock, default: "false", description: "the simulator is the /clock source"}
- group:
  - push_ros_namespace: {namespace: $(var namespace)}
  - node:
      pkg: terra_ros
      exec: wheel_sim
      name: wheel_sim
      param:
      - from: $(find-pkg-share terra_ros)/config/wheel_sim.yaml
      - {name: slip, value: $(var slip)}
      - {name: load_N, value: $(var load_N)}
      - {name: seed, value: $(var seed)}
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
