# Design study (flpee study run studies/pareto_w_power_water.yaml --jobs 2): the W-engine
# (models/w_engine.yaml), net power and thermal efficiency maximised, over the valve timing,
# the relief setting and the right column's bend (which breaks the W's left/right symmetry), from
# benchmarks/design_space_w.yaml; clearance >= 5 mm.  The heater temperature and the dry friction stay
# at the engine file's values.  Same report as studies/pareto_u_power_efficiency.yaml.  (Net power against
# water volume is no trade-off in this space: a shorter right bend gives both, a one-design front.)
engine: ../models/w_engine.yaml
name: pareto_w_power_efficiency
description: W-engine, net power and efficiency, four design variables, clearance >= 5 mm

design:
  variables:
    admission_close_level:        # level of hot_left (rise from rest) at which the admission closes
      paths: [valves.admission.close.level]
      lower: 10 mm
      upper: 50 mm
    exhaust_close_level:          # level of hot_left at which the exhaust closes on the way up
      paths: [valves.exhaust.close.level]
      lower: -20 mm
      upper: 20 mm
    relief_cracking_pressure:     # back-pressure valve setting (fully open at 0.75 bar)
      paths: [valves.discharge.cracking_pressure]
      lower: 0.45 bar
      upper: 0.7 bar
    right_bend_length:            # the right column's return bend alone (the left keeps 900 mm)
      paths: [columns.right.segments.bend.length]
      lower: 750 mm
      upper: 1050 mm

objectives:
  - {metric: net_power_w, direction: maximize}
  - {metric: efficiency, direction: maximize}

constraints:
  - {metric: min_clearance_m, min: 5 mm}

sampler: {name: nsga2, seed: 0, options: {population_size: 20}}
n_trials: 100
timeout: 15 min
trial_timeout: 120 s
baseline: true
