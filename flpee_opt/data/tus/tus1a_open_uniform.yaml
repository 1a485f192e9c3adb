# TUS1 (uniform): open cylinder heads, free oscillation of a uniform water U-tube (gravity effect).
# Reference: f = sqrt(2 g / L) / (2 pi), L = total liquid length (2 x 250 mm + 383 mm = 0.883 m -> 0.750 Hz,
# the 0.7-0.8 Hz of the paper's rig, Figure 8).  Frictionless: the reference has no losses.
name: tus1a_open_uniform
description: TUS1 open heads, uniform U, frictionless free oscillation
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: left, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: right, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
    initial: {displacement: 50 mm, velocity: 0 m/s}
chambers: []        # both heads open to the ambient
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 10 s, output_step: 20 ms}
