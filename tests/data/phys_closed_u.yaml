# Closed U engine: adiabatic gas chambers above both branches, no valves, no friction, no generator.
# Nothing leaves or enters: engine.energy (gas internal + liquid kinetic + gravity) is a constant of motion.
name: phys_closed_u
description: frictionless, adiabatic, valveless U engine with unequal branches
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}
columns:
  - name: u
    branches:
      - {name: b1, diameter: 40 mm, cylinder_height: 450 mm, rest_level: 250 mm}
      - {name: b2, diameter: 30 mm, cylinder_height: 450 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm}
    friction: {laminar_wall_friction: false}
    initial: {displacement: 0 mm, velocity: 0.3 m/s}
chambers:
  - name: c1
    branches: [b1]
    dead_volume: 0.05 L
    initial: {pressure: 1.2 bar, temperature: 400 K}
  - name: c2
    branches: [b2]
    dead_volume: 0.05 L
