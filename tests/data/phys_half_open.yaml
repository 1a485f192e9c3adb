# Half-open U: a heated chamber above b1 with an orifice to the ambient, b2 open to the ambient (so the
# ambient pressure does work on the column), a linear generator and all friction kinds.
# Used by tests/test_conservation.py for the energy balance with generator and ambient head work.
name: phys_half_open
description: heated chamber over one branch, other branch open, generator and friction
columns:
  - name: u
    branches:
      - {name: b1, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: b2, diameter: 30 mm, cylinder_height: 600 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 35 mm, minor_loss_k: 0.3}
    friction: {dry_force: 0.2 N, viscous_coefficient: 0.1 N*s/m, turbulent_coefficient: 0.5 N*s^2/m^2}
    generator: {damping: 0.5 N*s/m}
    initial: {displacement: 20 mm, velocity: 0 m/s}
chambers:
  - name: c1
    branches: [b1]
    dead_volume: 0.1 L
    wall: {conductance: 2 W/K, temperature: 450 K}
    initial: {pressure: 1.1 bar, temperature: 300 K}
valves:
  - {name: vent, kind: orifice, from: c1, to: ambient, diameter: 1 mm}
