# Gradient design optimisation (flpee optimize studies/optimize_u_power.yaml --out results/optimize_u_power):
# the reference U-engine (models/u_engine.yaml), net power maximised over six design variables, the
# periodic cycle solved at every iterate (event-aligned collocation, exact derivatives by the implicit-
# function theorem, SLSQP; flpee_opt.design.optimize).  The water must stay at least 10 mm from every
# cylinder head and branch bottom at every point of the cycle, the buffer tank below 2 bar, and the cycle
# stable.  Writes optimum.yaml (an overlay for `flpee pss --params` / `flpee simulate --params`),
# optimization.json, history.csv, comparison.csv and the cycle and p-V plots of the baseline and optimum.
engine: ../models/u_engine.yaml
name: optimize_u_power
description: U-engine, maximum net power over six design variables, clearance >= 10 mm, tank <= 2 bar

design:
  variables:
    # tube diameter: both branches and the return bend (the rig: 40 mm)
    diameter:
      paths: [columns.main.branches.cold.diameter, columns.main.branches.hot.diameter,
              columns.main.segments.bend.diameter]
      lower: 30 mm
      upper: 60 mm
    # water level at rest in both branches (the rig: 250 mm; cylinders 450 mm)
    rest_level:
      paths: [columns.main.branches.cold.rest_level, columns.main.branches.hot.rest_level]
      lower: 200 mm
      upper: 380 mm
    # length of the return bend (the rig: 383 mm)
    bend_length:
      paths: [columns.main.segments.bend.length]
      lower: 250 mm
      upper: 450 mm
    # admission cut-off: hot level (from rest) at which the admission closes on the way down (rig: 20 mm)
    admission_close_level:
      paths: [valves.admission.close.level]
      lower: -30 mm
      upper: 40 mm
    # exhaust closing level on the way up (rig: 0 mm)
    exhaust_close_level:
      paths: [valves.exhaust.close.level]
      lower: -20 mm
      upper: 40 mm
    # exhaust opening delay after the hot branch's bottom dead centre (rig: 0 ms; the study starts at 5 ms)
    exhaust_open_delay:
      paths: [valves.exhaust.open.delay]
      lower: 1 ms
      upper: 40 ms
      initial: 5 ms

objective: {metric: net_power_w, direction: maximize}

constraints:
  - {metric: min_clearance_m, min: 10 mm}   # every branch, head and bottom, at every collocation point
  - {metric: pressure_max_pa.tank, max: 2 bar}

starts: 4                                   # the baseline and 3 Latin-hypercube designs
seed: 0
options:
  max_iterations: 60
  verify_time_stepping: false               # flpee optimize --verify runs it
