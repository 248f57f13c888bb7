# Parameters of the thermal_model node (ROS 2 params file format).
# Units are in the names (SI; temperatures in degC). Every parameter is
# read-only: restart the node to change one. `ros2 param describe` (or the
# node's parameter descriptors) gives the unit and the allowed range.
/**:
  ros__parameters:
    machine_file: ''                # '' = the package's config/dk1200_x_axis.yaml
    solver: implicit                # implicit (theta method) or explicit
    dx_m: 0.001                     # FDM cell size
    dt_s: 60.0                      # largest model time step
    theta: 0.5                      # 0.5 Crank-Nicolson, 1.0 backward Euler
    joint_name: x                   # axis joint in JointState.name
    sensors: [front_bearing, rear_bearing, nut, motor, slide, beam, ambient_1, ambient_2]
    ambient_sensors: [ambient_1, ambient_2]   # their mean is the boundary temperature
    joint_topic: /axis/joint_states
    temperature_prefix: /axis/temperature/
    output_prefix: /axis/thermal/
    publish_rate_hz: 10.0           # profiles, compensation, predicted sensors (wall clock)
    offset_on_joint_state: true     # offset also on every JointState
    min_temperature_c: -50.0        # plausible sensor range; outside: rejected
    max_temperature_c: 200.0
    travel_margin_m: 0.005          # positions further outside the travel: rejected
    joint_stale_s: 1.0              # node clock; /diagnostics says STALE after this
    temperature_stale_s: 5.0
    max_gap_s: 5.0                  # longer gaps between axis samples: the nut rests
    max_backward_jump_s: 1.0        # a stamp further back resets the model
    max_forward_jump_s: 604800.0    # a stamp further ahead resets the model
    checkpoint_file: ''             # '' = $ROS_HOME/ballscrew_thermal/<node>.checkpoint.npz
    checkpoint_period_s: 60.0       # wall clock; 0 = only on shutdown
    checkpoint_max_age_s: 3600.0    # in stamp time; older checkpoints are not restored
    restore_checkpoint: true
    restart_bridge_s: 30.0          # downtime up to this: nut moved straight on; longer: rested
    reference_position_m: 0.0       # reference x of linear_compensation
    log_period_s: 5.0               # at most one log line per input and reason this often
    max_offset_m: 0.0003            # published offset magnitude is clamped to this (m)
    max_offset_rate_m_per_s: 0.00005  # and its change per stamp second (slew limit, m/s)
    lean_spin: true                 # false: rclpy's SingleThreadedExecutor (more CPU)
