# Larger W-tube Free Liquid Piston Ericsson Engine.
#
# Two U columns side by side; their inner branches ("hot_left", "hot_right") share one expansion space,
# their outer branches ("cold_left", "cold_right") are two compressors delivering into a common buffer
# tank (seed paper, section 2.2.1: "A larger W-tube liquid piston prototype").  With 80 mm cylinders
# (4x the U-engine's area), two columns and a longer stroke it displaces about 10x the U-engine's air
# volume; the longer, heavier columns and larger gas springs give a lower frequency (paper, Fig. 7c).
name: w_engine
description: Larger W-tube FLPEE (two U columns sharing the expansion chamber, heater 250 degC)

ambient:
  pressure: 1.01325 bar
  temperature: 20 degC

gas: air

liquid:
  name: water
  density: 998 kg/m^3
  viscosity: 1.0 mPa*s

columns:
  - name: left
    branches:
      # liquid length 2 x 350 mm + 900 mm = 1.6 m: open-U frequency sqrt(2 g / L)/(2 pi) = 0.557 Hz
      - {name: cold_left, diameter: 80 mm, cylinder_height: 700 mm, rest_level: 350 mm}
      - {name: hot_left, diameter: 80 mm, cylinder_height: 700 mm, rest_level: 350 mm}
    segments:
      - {name: bend, length: 900 mm, diameter: 80 mm, minor_loss_k: 0.3}   # return bend (Idelchik)
    friction:
      dry_force: 1.0 N                  # the paper's Figure 9c value, larger rig
      viscous_coefficient: 0.8 N*s/m    # scaled with the wetted perimeter of the U-engine's 0.2 N s/m
    initial: {displacement: -60 mm, velocity: 0 m/s}   # hot branch high: start at the expander's top
  - name: right
    branches:
      - {name: hot_right, diameter: 80 mm, cylinder_height: 700 mm, rest_level: 350 mm}
      - {name: cold_right, diameter: 80 mm, cylinder_height: 700 mm, rest_level: 350 mm}
    segments:
      - {name: bend, length: 900 mm, diameter: 80 mm, minor_loss_k: 0.3}
    friction:
      dry_force: 1.0 N
      viscous_coefficient: 0.8 N*s/m
    initial: {displacement: 60 mm, velocity: 0 m/s}    # the mirror image of the left column

chambers:
  - {name: compression_left, branches: [cold_left], dead_volume: 0.3 L}
  - {name: compression_right, branches: [cold_right], dead_volume: 0.3 L}
  - name: expansion
    branches: [hot_left, hot_right]     # the shared middle chamber of the W
    dead_volume: 0.6 L
    initial: {pressure: 1.6 bar, temperature: 250 degC}
  - name: tank
    volume: 15 L
    wall: {conductance: 2 W/K, temperature: 20 degC}    # ~0.35 m^2 steel wall, h ~ 5 W/(m^2 K)
    initial: {pressure: 1.6 bar, temperature: 20 degC}
  - name: heater
    volume: 1.5 L
    wall: {conductance: 150 W/K, temperature: 250 degC}  # finned heat exchanger of the 250 degC test (Fig. 7a)
    initial: {pressure: 1.6 bar, temperature: 250 degC}

valves:
  - {name: inlet_left, kind: check, from: ambient, to: compression_left, diameter: 25 mm,
     discharge_coefficient: 0.6, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: delivery_left, kind: check, from: compression_left, to: tank, diameter: 25 mm,
     discharge_coefficient: 0.6, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: inlet_right, kind: check, from: ambient, to: compression_right, diameter: 25 mm,
     discharge_coefficient: 0.6, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: delivery_right, kind: check, from: compression_right, to: tank, diameter: 25 mm,
     discharge_coefficient: 0.6, cracking_pressure: 1 kPa, full_open_pressure: 3 kPa}
  - {name: transfer, kind: orifice, from: tank, to: heater, diameter: 35 mm, discharge_coefficient: 0.8}
  - name: admission
    kind: controlled
    from: heater
    to: expansion
    diameter: 30 mm
    discharge_coefficient: 0.7
    initially_open: true
    open: {event: top, branch: hot_left, delay: 0 ms}
    close: {event: level, branch: hot_left, level: 30 mm, direction: falling, delay: 0 ms}
  - name: exhaust
    kind: controlled
    from: expansion
    to: ambient
    diameter: 35 mm
    discharge_coefficient: 0.7
    open: {event: bottom, branch: hot_left, delay: 0 ms}
    close: {event: level, branch: hot_left, level: 0 mm, direction: rising, delay: 0 ms}
  - name: discharge                     # useful output: back-pressure valve holding the tank at ~1.6 bar
    kind: check
    from: tank
    to: ambient
    diameter: 10 mm
    discharge_coefficient: 0.7
    cracking_pressure: 0.6 bar
    full_open_pressure: 0.75 bar
    output: true

simulation:
  poincare: {event: top, branch: hot_left}
