record: validate_test_u_cold20
engine: ../../models/u_engine.yaml
set: {}
date: '2026-12-15'
acquisition_rate: 500 Hz
time_column: time_s
notes: 'SYNTHETIC test record, truth {''chambers.heater.wall.temperature'': ''230
  degC''}'
operator: ''
channels:
  lidar:
    quantity: length
    unit: mm
    measures:
      branch: hot
    noise: 0.3
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: lidar (hot)
    notes: ''
  p_compression:
    quantity: pressure
    unit: kPa
    measures:
      chamber: compression
      quantity: pressure
    noise: 0.1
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
    noise: 0.05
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
    chambers.heater.wall.temperature: 230 degC
  truth_si:
    chambers.heater.wall.temperature: 503.15
  channels:
    lidar:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.3
    p_compression:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.1
    p_tank:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 0.05
    power:
      offset: 0.0
      float_sink_s2: 0.0
      noise: 1.0
  seed: 203
  jitter_s: 0.0002
  noise_added: true
  timestamps: actual
  t_end_s: 4.0
  simulation: reached t_end = 4.00397 s
  start: periodic cycle of the truth, 0.3 periods after its section
