# TUS3: as TUS2 with dry (Coulomb) friction: the amplitude falls linearly by 4 F/k per cycle and the
# column sticks in finite time inside the dead band |x - x_eq| <= F/k.
name: tus3_dry_friction
description: TUS3 closed heads, adiabatic gas springs, dry friction 0.5 N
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
    friction: {dry_force: 0.5 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
    initial: {displacement: 0 mm, velocity: 0.37 m/s}
chambers:
  - {name: head_left, branches: [left], dead_volume: 0.05 L}
  - {name: head_right, branches: [right], dead_volume: 0.05 L}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 3 s, output_step: 5 ms}
