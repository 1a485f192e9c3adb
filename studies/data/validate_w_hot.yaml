record: validate_w_hot
engine: ../../models/w_engine.yaml
set: {}
date: '2026-12-15'
acquisition_rate: 500 Hz
time_column: time_s
notes: 'SYNTHETIC: W-engine hot running, heater 250 degC (paper Fig. 7a), engine already
  running'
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
    sensor: lidar on a float (hot_left branch)
    notes: ''
  lidar_right:
    quantity: length
    unit: mm
    measures:
      branch: hot_right
    noise: 0.5
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: lidar on a float (hot_right branch)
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
  p_compression:
    quantity: pressure
    unit: kPa
    measures:
      chamber: compression_left
      quantity: pressure
      reference: gauge
    noise: 0.2
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: piezoresistive gauge transducer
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
  power:
    quantity: power
    unit: W
    measures:
      output: pneumatic_power
    noise: 1.0
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: flow meter x isentropic work of the discharged air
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
      offset: 3.0
      float_sink_s2: 0.0001
      noise: 0.5
    lidar_right:
      offset: -2.0
      float_sink_s2: 0.0001
      noise: 0.5
    p_expansion:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.2
    p_compression:
      offset: 0.3
      float_sink_s2: 0.0
      noise: 0.2
    p_tank:
      offset: 0.15
      float_sink_s2: 0.0
      noise: 0.1
    power:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 1.0
  seed: 101
  jitter_s: 0.0002
  noise_added: true
  timestamps: actual
  t_end_s: 8.0
  simulation: reached t_end = 8.00396 s
  start: periodic cycle of the truth, 0.3 periods after its section
