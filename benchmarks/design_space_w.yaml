# Random W-engine designs of benchmarks/pss_random_designs.py (--space w): heat source, valve timing,
# relief setting, friction, and the right column's bend independent of the left one, which breaks the
# W's left/right symmetry (the two columns then swing at different natural frequencies).
engine: ../models/w_engine.yaml

design:
  # the engine file's friction laws as they are: the truth of this benchmark is time-stepping, which runs an
  # oscillatory wall law at a declared frequency only (the design studies' default, 'geometric', ties it to
  # each design's own cycle in the periodic solve; docs/friction.md)
  friction: engine
  variables:
    # heater wall temperature: the heat source (the rig ran at 250 degC)
    heater_temperature:
      paths: [chambers.heater.wall.temperature]
      lower: 200 degC
      upper: 300 degC
    # admission cut-off: level of hot_left (rise from rest) at which the admission closes on the way down
    admission_close_level:
      paths: [valves.admission.close.level]
      lower: 10 mm
      upper: 50 mm
    # exhaust closing: level of hot_left on the way up
    exhaust_close_level:
      paths: [valves.exhaust.close.level]
      lower: -20 mm
      upper: 20 mm
    # relief (back-pressure) valve setting: its cracking pressure difference (fully open at 0.75 bar, so
    # the engine file's rule cracking < fully open holds over the whole range)
    relief_cracking_pressure:
      paths: [valves.discharge.cracking_pressure]
      lower: 0.45 bar
      upper: 0.7 bar
    # dry friction of the floats/seals, both columns
    dry_force:
      paths: [columns.left.friction.dry_force, columns.right.friction.dry_force]
      lower: 0.5 N
      upper: 2 N
    # the right column's return bend alone (the left keeps 900 mm)
    right_bend_length:
      paths: [columns.right.segments.bend.length]
      lower: 750 mm
      upper: 1050 mm
