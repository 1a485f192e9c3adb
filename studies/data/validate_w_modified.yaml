record: validate_w_modified
engine: ../../models/w_engine.yaml
set:
  columns.left.branches.cold_left.rest_level: 380 mm
  columns.left.branches.hot_left.rest_level: 380 mm
  columns.right.branches.cold_right.rest_level: 380 mm
  columns.right.branches.hot_right.rest_level: 380 mm
  chambers.heater.wall.temperature: 200 degC
  chambers.tank.volume: 5 L
  chambers.tank.initial.pressure: 1.4 bar
  chambers.heater.initial.pressure: 1.4 bar
  chambers.expansion.initial.pressure: 1.4 bar
date: '2026-12-15'
acquisition_rate: 500 Hz
time_column: time_s
notes: 'SYNTHETIC: W-engine without float, water level +30 mm, heater 200 degC, buffer
  5 L, started with the tank at 1.4 bar (paper Fig. 7b)'
operator: ''
channels:
  lidar_left:
    quantity: length
    unit: mm
    measures:
      branch: hot_left
    noise: 0.5
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: lidar (hot_left)
    notes: ''
  p_expansion:
    quantity: pressure
    unit: kPa
    measures:
      chamber: expansion
      quantity: pressure
    noise: 0.2
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: piezoresistive absolute transducer
    notes: ''
  p_tank:
    quantity: pressure
    unit: kPa
    measures:
      chamber: tank
      quantity: pressure
      reference: gauge
    noise: 0.1
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: piezoresistive gauge transducer
    notes: ''
synthetic:
  truth:
    columns.left.friction.dry_force: 1.1 N
    columns.right.friction.dry_force: 1.1 N
    chambers.heater.wall.conductance: 140 W/K
  truth_si:
    columns.left.friction.dry_force: 1.1
    columns.right.friction.dry_force: 1.1
    chambers.heater.wall.conductance: 140.0
  channels:
    lidar_left:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.5
    p_expansion:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.2
    p_tank:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.1
  seed: 102
  jitter_s: 0.0002
  noise_added: true
  timestamps: actual
  t_end_s: 10.0
  simulation: reached t_end = 10.0039 s
  start: 'the engine''s initial state with the record''s set:'
