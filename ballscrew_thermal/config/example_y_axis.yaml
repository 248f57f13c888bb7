# EXAMPLE, not a measured machine: a Y axis beside the DK-1200 X axis
# (dk1200_x_axis.yaml), to show a second twin on the same JointState topic.
# The values are plausible for a smaller axis of the same machine family, not
# taken from the paper: a shorter, thinner 32 mm screw with a 10 mm lead and
# the same 800 mm stroke (so the conditions of working_conditions.yaml run on
# it too), bearings sized for its 25 mm journal, and the X axis's calibrated
# heat fluxes and convection per unit area as a starting point.
# Calibrate it on the machine (`ballscrew-thermal calibrate`) before a
# controller applies its offset.
# SI units throughout (temperatures in degC); every key is checked on load.
name: example Y axis (not measured), 32 mm screw on 7005C/DF + 61905

screw:
  length_m: 1.3             # full length
  diameter_m: 0.032         # shaft diameter d
  lead_m: 0.010             # lead P_h
  travel_start_m: 0.25      # nut front edge at axis y = 0
  travel_m: 0.8             # moving range (250 .. 1050 mm)

nut:
  length_m: 0.1
  preload_n: 800.0          # about 5 % of C_a of a 32 mm nut
  axial_load_n: 0.0
  efficiency: 0.95

material:                   # bearing steel, as the X axis
  density_kg_per_m3: 7850.0
  youngs_modulus_pa: 200.0e9
  specific_heat_j_per_kg_k: 448.0
  conductivity_w_per_m_k: 70.0
  expansion_per_k: 12.0e-6

# ISO 15 boundary dimensions: 7005C is 25 x 47 x 12 mm (the DF pair 24 mm
# wide), 61905 is 25 x 42 x 9 mm; pitch diameter = (bore + outside) / 2.
front_bearing:
  designation: 7005C/DF
  width_m: 0.024
  pitch_diameter_m: 0.036
  rows: 2.0
  load_factor_f1: 0.00027
  equivalent_load_n: 120.0
  viscous_factor_f0: 2.0
  lubricant_viscosity_cst: 30.0
rear_bearing:
  designation: '61905'
  width_m: 0.009
  pitch_diameter_m: 0.0335
  rows: 1.0
  load_factor_f1: 0.0002
  equivalent_load_n: 80.0
  viscous_factor_f0: 1.5
  lubricant_viscosity_cst: 30.0

boundary:                   # the X axis's calibrated values (per unit area), a starting point
  q_front_w_per_m2: 1788.6
  q_rear_w_per_m2: 1027.3
  q_nut_w_per_m2: 605.7
  h_forced_w_per_m2_k: 67.2
  h_free_w_per_m2_k: 9.0
  reference_feed_m_per_min: 5.4

installation:
  method: fixed_supported
  prestretch_m: 0.0

ambient_c: 20.0

calibration_box:
  q_front_w_per_m2: [1000.0, 3000.0]
  q_rear_w_per_m2: [600.0, 2000.0]
  q_nut_w_per_m2: [300.0, 1200.0]
  h_forced_w_per_m2_k: [30.0, 120.0]
