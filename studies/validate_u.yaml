# Validation of the small U-engine (seed paper, Figure 7c: a much higher frequency, a similar stroke).
# The record is SYNTHETIC (flpee_opt.validation.examples): truth dry friction 0.55 N, viscous 0.22 N s/m,
# heater conductance 19 W/K (models/u_engine.yaml: 0.5, 0.2, 20), with noise, offsets and the float artefact.
name: u_engine_running
description: Small U-engine running, heater 250 degC (paper Fig. 7c)
engine: ../models/u_engine.yaml
records:
  - file: data/validate_u.csv
    prediction: periodic
channels:
  lidar: {offset: 1.5 mm, float_sink: 5e-5 s^2}
  p_compression: {}
  p_expansion: {}
  p_tank: {offset: 0.1 kPa}
  power: {}
tolerances:
  frequency: 2 %
  stroke: 5 %
  top: 5 mm
  bottom: 5 mm
  pressure_min: 3 kPa
  pressure_max: 3 kPa
  pressure_mean: 3 kPa
  power: 25 %
