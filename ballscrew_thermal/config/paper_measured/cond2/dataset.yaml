description: 'Reconstruction of the measured figures of Li et al. (Sections 4.2, 5),
  condition 2: Table 5 No. 2, 0-800 mm at 5.4 m/min for 3 h. From the paper: nut temperature
  rise 3 degC at the end; deviation at 0.8 m 88 um at the end (paper). Assumed: a
  first-order rise in time (tau 3600 s) through those end values, deviation linear
  in the distance of the nut mid-length (0.52 + x) from the fixed front bearing, ambient
  20 degC constant, the nut sensor every 60 s (variance 0.25 degC^2: the paper says
  "about"), sweeps every 30 min at 0, 0.2, ..., 0.8 m, joint states = the commanded
  motion at its reversals. No bearing temperatures: the paper gives none as numbers
  (only that the model is higher than the housing sensors).'
machine_file: config/dk1200_x_axis.yaml
