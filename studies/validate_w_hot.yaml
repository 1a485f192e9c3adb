# Validation of the W-engine in hot running, heater at 250 degC (seed paper, Figure 7a).
# The record is SYNTHETIC (flpee_opt.validation.examples): made from a model whose dry friction (1.1 N) and
# heater conductance (140 W/K) differ slightly from models/w_engine.yaml, with noise, sensor offsets and the
# float artefact of the lidars.  For a real record replace `file:` by your RUN.csv (+ RUN.yaml metadata).
name: w_engine_hot_running
description: W-engine hot running at 250 degC (paper Fig. 7a); the float artefact explains the gap at the bottom
engine: ../models/w_engine.yaml
records:
  - file: data/validate_w_hot.csv
    prediction: periodic          # the engine was running: compare with the model's periodic cycle
    window: [0.5 s, 8 s]
channels:
  lidar_left: {offset: 3 mm, float_sink: 1e-4 s^2}    # known lidar offset; float sinking at the bottom
  lidar_right: {offset: -2 mm, float_sink: 1e-4 s^2}
  p_expansion: {}
  p_compression: {offset: 0.3 kPa}
  p_tank: {offset: 0.15 kPa}
  power: {}
cycle_channel: lidar_left
tolerances:
  frequency: 2 %
  stroke: 5 %
  top: 5 mm
  bottom: 5 mm
  pressure_min: 3 kPa
  pressure_max: 3 kPa
  pressure_mean: 3 kPa
  power: 20 %
