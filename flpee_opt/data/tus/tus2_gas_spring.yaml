# TUS2: closed cylinder heads, free oscillation on two adiabatic gas springs (no wall exchange, no losses).
# Reference: omega^2 = (rho g A1 (1 + A1/A2) + gamma A1^2 (p1/V1 + p2/V2)) / m_eff at small amplitude;
# at large amplitude the period of the 1-DOF nonlinear ODE with p V^gamma = const, integrated by scipy.
# The column starts at rest position with a small velocity (the verification also runs a large amplitude).
name: tus2_gas_spring
description: TUS2 closed heads, adiabatic gas springs, frictionless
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
    initial: {displacement: 0 mm, velocity: 0.05 m/s}
chambers:
  - {name: head_left, branches: [left], dead_volume: 0.05 L}      # no wall: adiabatic
  - {name: head_right, branches: [right], dead_volume: 0.05 L}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 2 s, output_step: 5 ms}
