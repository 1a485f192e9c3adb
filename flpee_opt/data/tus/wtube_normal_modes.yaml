# W-tube with closed heads: two U columns whose inner branches share one gas chamber (adiabatic, no losses).
# Reference: the two normal-mode frequencies from the generalised eigenvalues of the linearised stiffness
# and mass matrices, K = diag(rho g A1 (1 + A1/A2)) + sum_chambers gamma p/V (dV/dx)(dV/dx)^T, M = diag(m_eff).
# Each mode is excited separately by initial velocities along its mode shape (set by the verification).
name: wtube_normal_modes
description: W-tube (two U columns sharing the middle chamber), closed heads, normal modes
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: left
    branches:
      - {name: outer_left, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: inner_left, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
  - name: right
    branches:
      - {name: inner_right, diameter: 50 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: outer_right, diameter: 50 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 50 mm}
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
chambers:
  - {name: head_left, branches: [outer_left], dead_volume: 0.05 L}
  - {name: middle, branches: [inner_left, inner_right], dead_volume: 0.1 L}
  - {name: head_right, branches: [outer_right], dead_volume: 0.08 L}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 2 s, output_step: 5 ms}
