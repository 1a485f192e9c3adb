# TUS5: as TUS2 with turbulent (quadratic) friction F = -c v|v|: energy dissipated per cycle
# (8/3) c omega^2 X^3 and hyperbolic amplitude decay 1/X_{n+1} - 1/X_n = 8 c / (3 m).  The damping is
# small (about 1 % of the amplitude per cycle) so that each cycle is nearly harmonic.
name: tus5_turbulent
description: TUS5 closed heads, adiabatic gas springs, turbulent friction 1 N s^2/m^2
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: left, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: right, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}     # no minor loss: c is the only quadratic loss
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 1 N*s^2/m^2,
               laminar_wall_friction: false}
    initial: {displacement: 0 mm, velocity: 0.2 m/s}
chambers:
  - {name: head_left, branches: [left], dead_volume: 0.05 L}
  - {name: head_right, branches: [right], dead_volume: 0.05 L}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 2 s, output_step: 5 ms}
