# Parameters of the thermal_model node (ROS 2 params file format).
# Units are in the names (SI; temperatures in degC). `ros2 param describe` (or
# the node's parameter descriptors) gives the unit, the allowed range and
# whether it is read-only. Those marked [dynamic] can be set while the node
# runs (`ros2 param set`, any parameter client), checked as at start; the
# others fix the model or the topics: restart the node to change one.
/**:
  ros__parameters:
    machine_file: ''                # [dynamic] '' = the package's dk1200_x_axis.yaml; a new file keeps the state
    solver: implicit                # implicit (theta method) or explicit
    dx_m: 0.001                     # FDM cell size
    dt_s: 60.0                      # largest model time step
    theta: 0.5                      # 0.5 Crank-Nicolson, 1.0 backward Euler
    joint_name: x                   # axis joint in JointState.name
    # the sensors duty_cycle_sim publishes; a machine may add motor, slide, beam (Table 6)
    sensors: [front_bearing, rear_bearing, nut, ambient_1, ambient_2]
    ambient_sensors: [ambient_1, ambient_2]   # their mean is the boundary temperature
    joint_topic: /axis/joint_states
    temperature_prefix: /axis/temperature/
    output_prefix: /axis/thermal/
    publish_rate_hz: 10.0           # [dynamic] periodic outputs but the profiles: line, predicted sensors, ... (wall clock)
    profile_rate_hz: 1.0            # [dynamic] temperature and growth profiles, 14 kB each (every round(10 / 1) outputs)
    min_step_s: 1.0                 # [dynamic] stamp time between model steps (the offset follows every position)
    offset_on_joint_state: true     # offset also on every JointState
    min_temperature_c: -50.0        # [dynamic] plausible sensor range; outside: rejected
    max_temperature_c: 200.0        # [dynamic]
    travel_margin_m: 0.005          # [dynamic] positions further outside the travel: rejected
    joint_stale_s: 1.0              # [dynamic] node clock; /diagnostics says STALE after this
    temperature_stale_s: 5.0        # [dynamic]
    max_gap_s: 5.0                  # [dynamic] longer gaps between axis samples: the nut rests
    max_backward_jump_s: 1.0        # [dynamic] a stamp further back resets the model
    max_forward_jump_s: 604800.0    # [dynamic] a stamp further ahead resets the model
    checkpoint_file: ''             # '' = $ROS_HOME/ballscrew_thermal/<node>.checkpoint.npz
    checkpoint_period_s: 60.0       # wall clock; 0 = only on shutdown
    checkpoint_max_age_s: 3600.0    # [dynamic] in stamp time; older checkpoints are not restored
    restore_checkpoint: true
    restart_bridge_s: 30.0          # [dynamic] downtime up to this: nut moved straight on; longer: rested
    reference_position_m: 0.0       # [dynamic] reference x of linear_compensation
    log_period_s: 5.0               # [dynamic] at most one log line per input and reason this often
    max_offset_m: 0.0003            # [dynamic] published offset magnitude is clamped to this (m)
    max_offset_rate_m_per_s: 0.00005  # [dynamic] and its change per stamp second (slew limit, m/s)
    lean_spin: true                 # false: rclpy's SingleThreadedExecutor (more CPU)
    observer: state                 # off | state | state+fluxes: Kalman filter on the bearing and nut sensors
    monitor_window_s: 600.0         # [dynamic] window of the residual monitor's NIS and signatures
    monitor_hold_s: 300.0           # [dynamic] a failing test this long is flagged (WARN in /diagnostics)
    monitor_nis: 4.0                # [dynamic] window mean NIS above this: inconsistent (1: consistent)
    buffer_dir: ''                  # rolling bag of the inputs; a flag keeps it as a data set ('' = none)
    buffer_keep_s: 14400.0          # stamp seconds the rolling bag keeps
    # the node's ROS side (NodeParams)
    input_reliability: best_effort  # best_effort: any publisher feeds the node; reliable: reliable ones only
    offset_mode: per_sample         # per_sample: an offset per JointState; rate: offset + line at publish_rate_hz
    stamped_outputs: true           # offset_stamped, linear_compensation_stamped (JointState + validity)
