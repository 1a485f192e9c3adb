# Open U-tube (no gas chambers, no valves), frictionless: the TUS1-type oscillation of the liquid alone.
# Used by tests/test_physics.py; diameters, friction and initial state are varied there with overrides.
name: phys_open_u
description: frictionless open U-tube, both branches open to the ambient
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: b1, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: b2, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction:
      dry_force: 0 N
      viscous_coefficient: 0 N*s/m
      turbulent_coefficient: 0 N*s^2/m^2
      minor_loss_k: 0
      laminar_wall_friction: false
    initial: {displacement: 1 mm, velocity: 0 m/s}
