# Working conditions of the DK-1200 X axis (Li et al., Tables 4 and 5).
# A condition is a list of segments played in order. In a segment the nut
# runs back and forth between p1_m and p2_m (axis coordinate x, 0..0.8 m) at
# feed_m_per_min for duration_s (paper Eq 30); feed 0 is an idle segment (the
# nut rests where it is; free convection only). Overrides replace the machine's
# boundary values (q_front_w_per_m2, q_rear_w_per_m2, q_nut_w_per_m2,
# h_forced_w_per_m2_k) for this condition.
conditions:
  '1':
    description: Table 5 No. 1, 0-400 mm at 5.4 m/min for 3 h
    segments:
      - {p1_m: 0.0, p2_m: 0.4, feed_m_per_min: 5.4, duration_s: 10800}
  '2':
    description: Table 5 No. 2, 0-800 mm at 5.4 m/min for 3 h
    segments:
      - {p1_m: 0.0, p2_m: 0.8, feed_m_per_min: 5.4, duration_s: 10800}
  '3':
    description: Table 5 No. 3, 200-800 mm at 5.4 m/min for 3 h
    segments:
      - {p1_m: 0.2, p2_m: 0.8, feed_m_per_min: 5.4, duration_s: 10800}
  '4':
    description: Table 5 No. 4, 600-800 mm at 5.4 m/min for 3 h
    segments:
      - {p1_m: 0.6, p2_m: 0.8, feed_m_per_min: 5.4, duration_s: 10800}
  '5':
    # Table 5 gives 100-600 mm for the first half hour, the text of Section
    # 3.3 says 100-300 mm; the table is taken here.
    description: Table 5 No. 5, 100-600, 300-400, 200-800 mm, 0.5 h each at 5.4 m/min
    segments:
      - {p1_m: 0.1, p2_m: 0.6, feed_m_per_min: 5.4, duration_s: 1800}
      - {p1_m: 0.3, p2_m: 0.4, feed_m_per_min: 5.4, duration_s: 1800}
      - {p1_m: 0.2, p2_m: 0.8, feed_m_per_min: 5.4, duration_s: 1800}
  # Table 4: the FDM / FEM comparison. "Location of the moving heat source
  # 466~1073.6 mm" is read as the screw coordinate of the nut's front edge,
  # the x(t) of Eq 29, so the axis coordinate runs 0.006-0.6136 m. The paper
  # gives neither feed nor duration: the Table 3 feed (5.4 m/min) and the 3 h
  # of conditions 1-4 are used. A is the same motion without nut heat.
  A:
    description: Table 4 A, bearings only (nut heat 0)
    overrides: {q_front_w_per_m2: 1332.5, q_rear_w_per_m2: 1200.0, q_nut_w_per_m2: 0.0,
                h_forced_w_per_m2_k: 70.0}
    segments:
      - {p1_m: 0.006, p2_m: 0.6136, feed_m_per_min: 5.4, duration_s: 10800}
  B:
    description: Table 4 B, bearings and nut moving over 466-1073.6 mm
    overrides: {q_front_w_per_m2: 1332.5, q_rear_w_per_m2: 1200.0, q_nut_w_per_m2: 865.2,
                h_forced_w_per_m2_k: 70.0}
    segments:
      - {p1_m: 0.006, p2_m: 0.6136, feed_m_per_min: 5.4, duration_s: 10800}
