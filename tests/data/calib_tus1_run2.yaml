record: calib_tus1_run2
engine: ../../models/rigs/tus1_open_u.yaml
set:
  columns.main.initial.displacement: -50 mm
date: '2026-12-12'
acquisition_rate: 100 Hz
time_column: time_s
notes: TUS1 free oscillation, released from about -50 mm
operator: ''
channels:
  lidar:
    quantity: length
    unit: mm
    measures:
      branch: left
    noise: 0.3
    calibration:
      gain: 1.0
      offset: 0.0
      reference: ''
    sensor: lidar on a float (left branch)
    notes: ''
synthetic:
  truth:
    columns.main.friction.dry_force: 0.02 N
    columns.main.friction.viscous_coefficient: 0.1 N*s/m
    columns.main.initial.displacement: -51.3 mm
  truth_si:
    columns.main.friction.dry_force: 0.02
    columns.main.friction.viscous_coefficient: 0.1
    columns.main.initial.displacement: -0.0513
  channels:
    lidar:
      offset: 1.5
      float_sink_s2: 0.001
      noise: 0.3
  seed: 12
  jitter_s: 0.001
  timestamps: actual
  t_end_s: 30
  simulation: reached t_end = 30.0198 s
