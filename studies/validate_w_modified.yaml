# Validation of the same W-engine with a higher water level (+30 mm), a lower heater temperature (200 degC)
# and a smaller buffer (5 L), float removed, started with the tank at 1.4 bar (seed paper, Figure 7b: the
# buffer line).  The record's metadata `set:` holds exactly these changes; the model takes them and only them.
# The record is SYNTHETIC (flpee_opt.validation.examples; truth: dry friction 1.1 N, heater conductance
# 140 W/K, noise), see docs/validation.md for running the same study on a real record.
name: w_engine_modified
description: W-engine, water level +30 mm, heater 200 degC, buffer 5 L, no float, start-up (paper Fig. 7b)
engine: ../models/w_engine.yaml
records:
  - file: data/validate_w_modified.csv
    prediction: transient         # simulate from the record's initial conditions (its set:)
    rise_window: [0 s, 5 s]       # start-up: rate of rise of the tank pressure
    window: [6.5 s, 10 s]         # cycle indicators once running
channels:
  lidar_left: {}                  # no float on this run
  p_expansion: {}
  p_tank: {rate_of_rise: true}
tolerances:
  frequency: 2 %
  stroke: 5 %
  top: 5 mm
  bottom: 5 mm
  pressure_min: 3 kPa
  pressure_max: 3 kPa
  pressure_mean: 3 kPa
  rate_of_rise: 30 %
