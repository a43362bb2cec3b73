# Parameters of the rover_estimator node (terra_ros/nodes/rover_estimator.py).
/**:
  ros__parameters:
    config: rover.yaml            # mass, geometry, wheel, contact, dynamic; soil_prior declared there
    wheel_names: [fl, fr, rl, rr] # output namespaces: front-left, front-right, rear-left, rear-right
    joint_names: [fl, fr, rl, rr] # the same wheels' names in joint_states
    update_period_s: 0.5
