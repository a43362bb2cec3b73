# ROS 2 parameters of the estimator node (terra_ros.nodes.estimator):
#   estimator --ros-args --params-file config/estimator_node.yaml
# The filter's own tuning lives in estimator_params (config/estimator.yaml).
# '/**' applies to any node name and namespace (-r __node:=sim1, -r __ns:=/fl).
/**:
  ros__parameters:
    estimator_params: estimator.yaml   # a path, or a name in share/terra_ros/config; '' = defaults
    publish_rate_Hz: 20.0              # /terra/estimate/*, /terra/predicted/*, /terra/residual/*
    diagnostics_period_s: 0.5          # /diagnostics, steady clock (also when the data stops)
    topic_timeout_s: 2.0               # a measurement topic silent this long is reported
    event_hold_s: 5.0                  # resets / rejected / unpaired stay reported this long
    max_pending: 3000                  # incomplete stamps kept while pairing (3 s at 1 kHz: DDS resends)
    pair_window_s: 2.0                 # an incomplete stamp this far behind a complete one is dropped
    early_buffer: 20000                # samples kept until /testbed/config arrives (DDS matches it in any order)
    drain_budget: 2000                 # queued measurement messages taken per poll
    poll_period_s: 0.05                # the measurement queues are taken every 50 ms (steady clock)
    qos_depth: 2000                    # history depth of the measurement subscriptions
    own_stamps_after: 500              # wrench messages without an exact stamp match: then own stamps
    own_stamps_wait_s: 2.0             # own stamps: how long a sample waits for a quiet topic
    own_stamps_reorder_s: 0.0          # own stamps: messages this far out of stamp order sorted in
    diagnostics_name: ""               # '' = terra_ros + the node's full name (terra_ros/fl/estimator)
    use_sim_time: false                # true with a /clock source (wheel_sim publish_clock, bag --clock)
