# The simulated rover and the estimator in rover mode (ROS 2 YAML launch format).
#   ros2 launch terra_ros rover.launch.yaml [with_sinkage:=false]
# On a real rover start only the estimator and remap its inputs (docs/rover.md, "On a rover").
launch:
- arg: {name: with_sinkage, default: "true", description: "rover_sim publishes <w>/wheel/sinkage"}
- arg: {name: namespace, default: "", description: "namespace of both nodes"}
- node:
    pkg: terra_ros
    exec: rover_sim
    name: rover_sim
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share terra_ros)/config/rover_sim.yaml}
    - {name: publish_sinkage, value: $(var with_sinkage)}
- node:
    pkg: terra_ros
    exec: rover_estimator
    name: rover_estimator
    namespace: $(var namespace)
    param:
    - {from: $(find-pkg-share terra_ros)/config/rover_estimator.yaml}
