record: calib_tus12a_run1
engine: ../../models/rigs/tus12a_tank_u.yaml
set: {}
date: '2026-12-12'
acquisition_rate: 100 Hz
time_column: time_s
notes: TUS12a depressurisation through the discharge orifice (dry friction 0.5 N)
operator: ''
channels:
  p_tank:
    quantity: pressure
    unit: kPa
    measures:
      chamber: tank
      quantity: pressure
      reference: gauge
    noise: 0.02
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: piezoresistive gauge, 0-20 kPa
    notes: ''
  lidar:
    quantity: length
    unit: mm
    measures:
      branch: tank_side
    noise: 0.5
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: lidar on a float (tank-side branch)
    notes: ''
synthetic:
  truth:
    valves.discharge.discharge_coefficient: 0.65
    columns.main.friction.dry_force: 0.5 N
  truth_si:
    valves.discharge.discharge_coefficient: 0.65
    columns.main.friction.dry_force: 0.5
  channels:
    p_tank:
      offset: 0.15
      float_sink_s2: 0.0
      noise: 0.02
    lidar:
      offset: 3.0
      float_sink_s2: 0.002
      noise: 0.5
  seed: 21
  jitter_s: 0.001
  timestamps: actual
  t_end_s: 15
  simulation: reached t_end = 15.0194 s
