# Gradient design optimisation of the W-engine (flpee optimize studies/optimize_w_power.yaml): net power
# maximised with the two columns' geometry as independent variables (each column its own tube diameter,
# water level and bend length; a W whose columns differ swings asymmetrically) and the admission cut-off.
# The water stays at least 10 mm from every cylinder head and branch bottom at every collocation point,
# the buffer tank below 2 bar, the cycle stable.  Same outputs as studies/optimize_u_power.yaml.
engine: ../models/w_engine.yaml
name: optimize_w_power
description: W-engine, maximum net power, independent geometry of both columns, clearance >= 10 mm

design:
  variables:
    left_diameter:               # the left column's branches and bend (the rig: 80 mm)
      paths: [columns.left.branches.cold_left.diameter, columns.left.branches.hot_left.diameter,
              columns.left.segments.bend.diameter]
      lower: 70 mm
      upper: 90 mm
    right_diameter:
      paths: [columns.right.branches.hot_right.diameter, columns.right.branches.cold_right.diameter,
              columns.right.segments.bend.diameter]
      lower: 70 mm
      upper: 90 mm
    left_rest_level:             # water level at rest in the left column (the rig: 350 mm, cylinders 700 mm)
      paths: [columns.left.branches.cold_left.rest_level, columns.left.branches.hot_left.rest_level]
      lower: 300 mm
      upper: 400 mm
    right_rest_level:
      paths: [columns.right.branches.hot_right.rest_level, columns.right.branches.cold_right.rest_level]
      lower: 300 mm
      upper: 400 mm
    left_bend_length:            # the return bends (the rig: 900 mm each)
      paths: [columns.left.segments.bend.length]
      lower: 800 mm
      upper: 1000 mm
    right_bend_length:
      paths: [columns.right.segments.bend.length]
      lower: 800 mm
      upper: 1000 mm
    admission_close_level:       # level of hot_left at which the admission closes (the rig's value)
      paths: [valves.admission.close.level]
      lower: 10 mm
      upper: 50 mm

objective: {metric: net_power_w, direction: maximize}

constraints:
  - {metric: min_clearance_m, min: 10 mm}
  - {metric: pressure_max_pa.tank, max: 2 bar}

starts: 2
seed: 0
options:
  max_iterations: 60
