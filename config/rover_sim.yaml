# Parameters of the rover_sim node (terra_ros/nodes/rover_sim.py); `ros2 run terra_ros
# rover_sim --ros-args --params-file config/rover_sim.yaml`.
/**:
  ros__parameters:
    config: rover.yaml            # body, wheels, the simulation's soil, sensors
    slip: 0.3                     # climb steadily at this front slip (the grade follows)
    publish_sinkage: true         # <w>/wheel/sinkage at sensors.sinkage_rate_Hz
    seed: 0
    truth_period_s: 1.0
