# X axis of the DK-1200 CNC milling machine (Li et al., Tables 1-3).
# SI units throughout (temperatures in degC); every key is checked on load.
name: DK-1200 X axis, PMI ball screw on 7006C/DF + 61906

screw:                      # paper Table 1
  length_m: 1.8             # full length
  diameter_m: 0.037         # shaft diameter d
  lead_m: 0.012             # lead P_h
  travel_start_m: 0.46      # effective start point: nut front edge at axis x = 0
  travel_m: 0.8             # effective moving range (460 .. 1260 mm)

nut:                        # paper Table 1 and Eqs 6-9
  length_m: 0.12            # length of nut L_n
  preload_n: 1000.0         # F_nut_b: estimate (about 5 % of C_a of a 40 mm nut); not in the paper
  axial_load_n: 0.0         # F_nut_a: no cutting force during the tests
  efficiency: 0.95          # eta, paper: 0.95-0.98

material:                   # paper Table 2
  density_kg_per_m3: 7850.0
  youngs_modulus_pa: 200.0e9
  specific_heat_j_per_kg_k: 448.0
  conductivity_w_per_m_k: 70.0
  expansion_per_k: 12.0e-6

# The paper names the bearings (Section 3.1) but gives no widths. Widths are
# the ISO 15 boundary dimensions of the designations: 7006C is 30 x 55 x 13 mm,
# so the DF pair is 26 mm wide; 61906 is 30 x 47 x 9 mm. Pitch diameters are
# (bore + outside diameter) / 2. The friction factors (Harris, Rolling bearing
# analysis, for grease lubrication) and loads are estimates; they only set how
# the bearing heat changes with speed away from the reference feed (Eqs 1-4).
front_bearing:
  designation: 7006C/DF
  width_m: 0.026
  pitch_diameter_m: 0.0425
  rows: 2.0
  load_factor_f1: 0.00027   # 0.001 (P0/C0)^0.33, angular contact
  equivalent_load_n: 150.0  # light preload of the DF pair
  viscous_factor_f0: 2.0    # single-row angular contact, grease
  lubricant_viscosity_cst: 30.0
rear_bearing:
  designation: '61906'
  width_m: 0.009
  pitch_diameter_m: 0.0385
  rows: 1.0
  load_factor_f1: 0.0002    # 0.0007 (P0/C0)^0.5, deep groove
  equivalent_load_n: 100.0
  viscous_factor_f0: 1.5    # deep groove, grease
  lubricant_viscosity_cst: 30.0

# Paper Table 3 (ambient 20 degC, feed 5.4 m/min). x1..x4 = front bearing,
# rear bearing and nut heat flux, forced convection coefficient.
boundary:                   # after optimisation (used by the model)
  q_front_w_per_m2: 1788.6
  q_rear_w_per_m2: 1027.3
  q_nut_w_per_m2: 605.7
  h_forced_w_per_m2_k: 67.2
  h_free_w_per_m2_k: 9.0    # free convection, constant (paper Section 3.2)
  reference_feed_m_per_min: 5.4
boundary_before_optimisation:
  q_front_w_per_m2: 2015.0
  q_rear_w_per_m2: 1200.0
  q_nut_w_per_m2: 565.2
  h_forced_w_per_m2_k: 70.0
  h_free_w_per_m2_k: 9.0
  reference_feed_m_per_min: 5.4

installation:               # paper Fig. 6: fixed at the front, supported at the rear
  method: fixed_supported   # or fixed_fixed with prestretch_m > 0
  prestretch_m: 0.0

ambient_c: 20.0             # T0

# Bounds of x1..x4 that calibration keeps to (paper Eq 35, the prior for this
# machine). A fit that ends on a bound is reported as a finding and refitted in
# a box widened to 0.2x..5x of the boundary values above.
calibration_box:
  q_front_w_per_m2: [1500.0, 2500.0]
  q_rear_w_per_m2: [1000.0, 1800.0]
  q_nut_w_per_m2: [400.0, 1000.0]
  h_forced_w_per_m2_k: [50.0, 100.0]
