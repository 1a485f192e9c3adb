# Every valve kind between chambers and the ambient: check valves (inlet, delivery), an orifice (bleed),
# controlled valves triggered by top / level / bottom / opened events (admission, exhaust), and a wall.
# Used by tests/test_conservation.py for the gas mass balance.
name: phys_valves
description: compressor-expander U with all valve kinds
columns:
  - name: u
    branches:
      - {name: b1, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: b2, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction: {viscous_coefficient: 0.2 N*s/m}
    initial: {displacement: -30 mm, velocity: 0.1 m/s}
chambers:
  - {name: c1, branches: [b1], dead_volume: 0.05 L}
  - name: c2
    branches: [b2]
    dead_volume: 0.05 L
    initial: {pressure: 1.5 bar, temperature: 450 K}
  - name: tank
    volume: 1 L
    wall: {conductance: 0.5 W/K, temperature: 300 K}
    initial: {pressure: 1.3 bar}
valves:
  - {name: inlet, kind: check, from: ambient, to: c1, diameter: 10 mm, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: delivery, kind: check, from: c1, to: tank, diameter: 10 mm, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: bleed, kind: orifice, from: tank, to: ambient, diameter: 2 mm}
  - name: admission
    kind: controlled
    from: tank
    to: c2
    diameter: 8 mm
    initially_open: true
    open: {event: top, branch: b2}
    close: {event: level, branch: b2, level: 10 mm, direction: falling}
  - name: exhaust
    kind: controlled
    from: c2
    to: ambient
    diameter: 10 mm
    open: {event: bottom, branch: b2}
    close: {event: opened, delay: 0.2 s}
