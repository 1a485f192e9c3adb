# Open uniform U-tube with the laminar oscillatory wall law (issue 17, the carry-over study
# studies/calibrate_friction_carryover.yaml).  As built: the 40 mm rig geometry of models/rigs/tus1_open_u.yaml
# (2 x 250 mm of liquid in the branches + a 383 mm bend: L = 0.883 m), no other loss, so the free decay is
# set by the wall friction alone.  friction.frequency is the column's natural frequency sqrt(2 g / L) / (2 pi)
# (0.750093 Hz here); the second geometry of the study (30 mm, L = 0.70 m) sets it to its own (0.8424 Hz).
# wall_multiplier is what the study fits.
name: friction_carryover_u
description: open uniform U-tube, laminar oscillatory wall friction only (friction carry-over study)
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: left, diameter: 40 mm, cylinder_height: 600 mm, rest_level: 250 mm}
      - {name: right, diameter: 40 mm, cylinder_height: 600 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction: {dry_force: 0 N, viscous_coefficient: 0 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: true, wall_law: oscillatory, frequency: 0.750093 Hz,
               wall_multiplier: 1}
    initial: {displacement: -60 mm, velocity: 0 m/s}
chambers: []        # both heads open to the ambient
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 20 s, output_step: 10 ms, poincare: {event: top, branch: left}}
