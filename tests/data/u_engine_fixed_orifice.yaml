# TEST FIXTURE: models/u_engine.yaml with the discharge relief valve replaced by a fixed orifice, whose
# periodic cycle is unstable (README, 'Why the shipped engines discharge through a back-pressure valve').
# Small U-tube Free Liquid Piston Ericsson Engine (reference engine of flpee_opt).
#
# Layout (seed paper, sections 2.1-2.2): the left branch "cold" of a water U-tube compresses ambient air
# through two check valves into a buffer tank; the tank feeds an electric heater at ~250 degC; heated air
# is admitted into the space above the right branch "hot" through a controlled admission valve, expands
# and is exhausted to the ambient through a controlled exhaust valve.  The surplus compressed air leaves
# the tank through a back-pressure (relief) check valve (the "discharge" to the external expander): it is the useful output.
name: u_engine_fixed_orifice
description: Small U-tube FLPEE prototype (open-U oscillation 0.75 Hz, heater 250 degC)

ambient:
  pressure: 1.01325 bar        # standard atmosphere
  temperature: 20 degC         # laboratory

gas: air                       # gamma = 1.4, r = 287.05 J/(kg K)

liquid:
  name: water
  density: 998 kg/m^3          # water at 20 degC
  viscosity: 1.0 mPa*s         # water at 20 degC

columns:
  - name: main
    branches:
      # Liquid length 2 x 250 mm + 383 mm bend = 0.883 m gives the open-U frequency
      # sqrt(2 g / L) / (2 pi) = 0.750 Hz, the 0.7-0.8 Hz of the paper's TUS1 (Figure 8).
      - name: cold             # compression branch
        diameter: 40 mm
        cylinder_height: 450 mm
        rest_level: 250 mm
      - name: hot              # expansion branch
        diameter: 40 mm
        cylinder_height: 450 mm
        rest_level: 250 mm
    segments:
      - name: bend
        length: 383 mm
        diameter: 40 mm
        minor_loss_k: 0.3       # 180 degree return bend, long radius (Idelchik)
    friction:
      dry_force: 0.5 N          # the paper's Figure 9b value of the dry friction coefficient
      viscous_coefficient: 0.2 N*s/m   # float guides and oscillating boundary layer (order of magnitude)
      turbulent_coefficient: 0 N*s^2/m^2
    generator:
      damping: 0 N*s/m          # pure compressed-air generator: no linear generator on this rig
    initial:
      displacement: -40 mm      # cold branch low, hot branch high: start at the expander's top
      velocity: 0 m/s

chambers:
  - name: compression
    branches: [cold]
    dead_volume: 0.05 L         # head, valve ports and sensor bores
  - name: expansion
    branches: [hot]
    dead_volume: 0.05 L
    initial: {pressure: 1.6 bar, temperature: 250 degC}
  - name: tank
    volume: 2 L                 # buffer tank of Figure 4
    wall: {conductance: 0.5 W/K, temperature: 20 degC}   # ~0.09 m^2 of steel wall, h ~ 5 W/(m^2 K) inside
    initial: {pressure: 1.6 bar, temperature: 20 degC}
  - name: heater
    volume: 0.2 L               # electric hot-source heat exchanger of Figure 3
    wall: {conductance: 20 W/K, temperature: 250 degC}
    initial: {pressure: 1.6 bar, temperature: 250 degC}

valves:
  - name: inlet
    kind: check
    from: ambient
    to: compression
    diameter: 12 mm
    discharge_coefficient: 0.6
    cracking_pressure: 1 kPa
    full_open_pressure: 3 kPa
  - name: delivery
    kind: check
    from: compression
    to: tank
    diameter: 12 mm
    discharge_coefficient: 0.6
    cracking_pressure: 1 kPa
    full_open_pressure: 3 kPa
  - name: transfer              # pipe from the tank to the heater
    kind: orifice
    from: tank
    to: heater
    diameter: 15 mm
    discharge_coefficient: 0.8
  - name: admission
    kind: controlled
    from: heater
    to: expansion
    diameter: 12 mm
    discharge_coefficient: 0.7
    initially_open: true
    open: {event: top, branch: hot, delay: 0 ms}
    close: {event: level, branch: hot, level: 20 mm, direction: falling, delay: 0 ms}
  - name: exhaust
    kind: controlled
    from: expansion
    to: ambient
    diameter: 15 mm
    discharge_coefficient: 0.7
    open: {event: bottom, branch: hot, delay: 0 ms}
    close: {event: level, branch: hot, level: 0 mm, direction: rising, delay: 0 ms}
  - name: discharge             # fixed orifice instead of the relief valve: its mean flow at the tank's
    kind: orifice               # 1.6 bar matches the relief valve's delivered flow (0.081 g/s), so the
    from: tank                  # cycle sits near the shipped engine's, but the tank equilibrium is unstable
    to: ambient                 # (surplus air ~linear in overpressure, orifice flow ~sqrt)
    diameter: 0.634 mm
    discharge_coefficient: 0.7
    output: true

simulation:
  poincare: {event: top, branch: hot}
