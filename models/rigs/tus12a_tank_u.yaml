# TUS12a rig (seed paper, Table 1 and Figure 9): depressurisation of a tank through a discharge orifice.
# The tank is the gas space above the left branch of a water U-tube (plus a 2 L vessel on top of it); the
# right branch is open.  At rest the overpressure holds the left level down by the hydrostatic head;
# when the discharge orifice is opened (t = 0) the tank empties in a fraction of a second and the column,
# released, oscillates and damps: the paper's Figure 9, where the dry friction was tuned by hand to
# 0.5 or 1 (N).  Calibration case: dry friction and the discharge coefficient are fitted to the tank
# pressure and the lidar record of the left level.
#
# Initial state: the column is in hydrostatic equilibrium with the tank, x0 = -dp / (rho g (1 + A1/A2)):
# dp = 998 * 9.80665 * 2 * 0.2 m = 3914.8 Pa for x0 = -200 mm.
name: tus12a_tank_u
description: TUS12a rig - tank over one branch of a U-tube, discharged through an orifice (calibration case)

ambient: {pressure: 1.01325 bar, temperature: 20 degC}
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}

columns:
  - name: main
    branches:
      - {name: tank_side, diameter: 80 mm, cylinder_height: 1000 mm, rest_level: 500 mm}
      - {name: open_side, diameter: 80 mm, cylinder_height: 1000 mm, rest_level: 500 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 80 mm, minor_loss_k: 0.3}
    friction:
      dry_force: 0.5 N                  # the paper's Figure 9b value (fitted by studies/calibrate_tus12a.yaml)
      viscous_coefficient: 0.2 N*s/m
      turbulent_coefficient: 0 N*s^2/m^2
    initial: {displacement: -200 mm, velocity: 0 m/s}

chambers:
  - name: tank
    branches: [tank_side]
    dead_volume: 2 L                    # the vessel on top of the branch
    wall: {conductance: 0.5 W/K, temperature: 20 degC}
    initial: {pressure: 105239.8 Pa, temperature: 20 degC}   # 1.01325 bar + 3914.8 Pa (equilibrium)

valves:
  - name: discharge
    kind: orifice
    from: tank
    to: ambient
    diameter: 10 mm
    discharge_coefficient: 0.65

simulation:
  poincare: {event: top, branch: tank_side}
