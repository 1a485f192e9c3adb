# TUS1c: open U-tube, free oscillation damped by the laminar oscillatory wall friction of the liquid
# (friction.wall_law: oscillatory).  The verification case runs this file at two diameters and two bend
# lengths, each with friction.frequency set to that column's natural frequency sqrt(2 g / L) / (2 pi), and
# compares the logarithmic decrement of the time-stepped free decay with the exact laminar solution: the
# dominant root of the U-tube's characteristic equation with the pipe's Womersley impedance.
name: tus1c_oscillatory_wall
description: TUS1c open heads, uniform U, laminar oscillatory wall friction (Womersley)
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
               laminar_wall_friction: true, wall_law: oscillatory, frequency: 0.75 Hz}
    initial: {displacement: 50 mm, velocity: 0 m/s}
chambers: []        # both heads open to the ambient
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 10 s, output_step: 20 ms}
