# TUS21: closed valves (closed heads, adiabatic gas springs), free response with a linear generator
# c_g = 2 N s/m and viscous friction 1 N s/m.  Energy bookkeeping: E(0) - E(t) = W_generator + W_friction;
# over the full decay the generator receives c_g / (c_g + c) of the initial kinetic energy m v0^2 / 2.
name: tus21_generator
description: TUS21 closed heads, free response with a linear generator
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
    friction: {dry_force: 0 N, viscous_coefficient: 1 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
    generator: {damping: 2 N*s/m}
    initial: {displacement: 0 mm, velocity: 0.5 m/s}
chambers:
  - {name: head_left, branches: [left], dead_volume: 0.05 L}
  - {name: head_right, branches: [right], dead_volume: 0.05 L}
simulation: {rtol: 1e-11, atol: 1e-13, t_end: 6 s, output_step: 5 ms}
