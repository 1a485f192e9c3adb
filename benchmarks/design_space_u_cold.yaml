# Dying U-engine designs of benchmarks/pss_random_designs.py (--space u_cold): the geometry of
# design_space_u.yaml with a heater wall of 20-110 degC, where the U-engine does not sustain itself (at
# the rig's geometry it runs down below about 120 degC).  The benchmark also evaluates the rig's geometry
# at 30, 40, ..., 80 degC (`extra_designs`, the other variables at the engine file's values) and measures
# how long the verdict "no self-sustained cycle" takes on the designs whose long time-stepping dies.
engine: ../models/u_engine.yaml

design:
  # the engine file's friction laws as they are: the truth of this benchmark is time-stepping, which runs an
  # oscillatory wall law at a declared frequency only (the design studies' default, 'geometric', ties it to
  # each design's own cycle in the periodic solve; docs/friction.md)
  friction: engine
  variables:
    heater_temperature:
      paths: [chambers.heater.wall.temperature]
      lower: 20 degC
      upper: 110 degC
    diameter:
      paths: [columns.main.branches.cold.diameter, columns.main.branches.hot.diameter,
              columns.main.segments.bend.diameter]
      lower: 30 mm
      upper: 50 mm
    rest_level:
      paths: [columns.main.branches.cold.rest_level, columns.main.branches.hot.rest_level]
      lower: 200 mm
      upper: 300 mm
    bend_length:
      paths: [columns.main.segments.bend.length]
      lower: 300 mm
      upper: 450 mm

extra_designs:
  - {heater_temperature: 30 degC}
  - {heater_temperature: 40 degC}
  - {heater_temperature: 50 degC}
  - {heater_temperature: 60 degC}
  - {heater_temperature: 70 degC}
  - {heater_temperature: 80 degC}
