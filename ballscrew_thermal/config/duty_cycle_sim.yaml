# Parameters of the duty_cycle_sim node (ROS 2 params file format).
/**:
  ros__parameters:
    condition: '2'                  # key of the conditions file (Table 5: 1-5, Table 4: A, B)
    conditions_file: ''             # '' = the package's config/working_conditions.yaml
    machine_file: ''                # '' = the package's config/dk1200_x_axis.yaml
    time_scale: 1.0                 # simulated seconds per wall-clock second
    publish_clock: false            # publish /clock for nodes with use_sim_time
    tick_rate_hz: 50.0              # wall-clock rate of publishing (and of /clock)
    joint_rate_hz: 10.0             # JointState rate in simulated time
    temperature_rate_hz: 1.0        # per sensor, in simulated time
    noise_std_c: 0.05               # sensor noise (published as variance)
    seed: 0
    joint_name: x
    sensors: [front_bearing, rear_bearing, nut, ambient_1, ambient_2]
    joint_topic: /axis/joint_states
    temperature_prefix: /axis/temperature/
    start_time_s: 0.0               # stamp of the start; 0 = wall clock now
    on_end: exit                    # exit (code 0, after linger_s) or hold (rest, keep going)
    linger_s: 1.0
    wait_for_subscribers: 0         # start once /axis/joint_states has this many subscribers
    solver: implicit
    dx_m: 0.001
    dt_s: 60.0
    # further axes moved in the same JointState (bringup --axes x,y sets them), one
    # machine file and temperature prefix each; quote joint names YAML reads as booleans:
    # extra_joints: ['y']
    # extra_machine_files: [config/example_y_axis.yaml]
    # extra_temperature_prefixes: [/axis_y/temperature/]
