# TUS12c (paper Figure 9): the buffer tank (1 L, 5 kPa above ambient) discharges through an orifice into
# the closed head of one branch of a U; the other branch is open.  The column is pushed down, oscillates
# and settles.  Strong wall exchange (isothermal gas) and viscous friction make the final state closed
# form: equal pressures, total gas mass conserved, gravity + pressure in balance.  The first swing is
# compared with a separately written scipy model of tank + orifice + head + column; the energy
# bookkeeping (stored energy, heat, ambient work, friction) must close.
name: tus12c_tank_drives_u
description: TUS12c buffer tank discharging into one branch of a U (Figure 9)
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
    friction: {dry_force: 0 N, viscous_coefficient: 3 N*s/m, turbulent_coefficient: 0 N*s^2/m^2,
               laminar_wall_friction: false}
    initial: {displacement: 0 mm, velocity: 0 m/s}
chambers:
  - name: head
    branches: [left]
    dead_volume: 0.05 L
    wall: {conductance: 50 W/K, temperature: 20 degC}
    initial: {pressure: 1.01325 bar, temperature: 20 degC}
  - name: tank
    volume: 1 L
    wall: {conductance: 500 W/K, temperature: 20 degC}
    initial: {pressure: 106.325 kPa, temperature: 20 degC}
valves:
  - {name: feed, kind: orifice, from: tank, to: head, diameter: 4 mm, discharge_coefficient: 0.7}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 8 s, output_step: 5 ms}
