# TUS1 (non-uniform): open heads, branches and connecting pipe of different diameters.
# Reference: f = sqrt(g (1/A1 + 1/A2) / sum_i L_i/A_i) / (2 pi)   (liquid at rest in both branches + pipe).
name: tus1b_open_nonuniform
description: TUS1 open heads, non-uniform U (40 mm / 60 mm branches, 36 mm pipe), frictionless
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: left, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: right, diameter: 60 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: pipe, length: 250 mm, diameter: 36 mm}
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
    initial: {displacement: 30 mm, velocity: 0 m/s}
chambers: []
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 10 s, output_step: 20 ms}
