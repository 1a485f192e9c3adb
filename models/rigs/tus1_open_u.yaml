# TUS1 rig (seed paper, Table 1 and Figure 8): a water U-tube with both cylinder heads open, released
# from a displaced level and left to oscillate freely.  Calibration case: the losses of the column
# (dry and viscous friction) are fitted to the lidar record of one branch level.
#
# Geometry as the reference U-engine (models/u_engine.yaml): 2 x 250 mm of liquid in 40 mm branches plus a
# 383 mm bend, i.e. a liquid length of 0.883 m and an open-U frequency sqrt(2 g / L) / (2 pi) = 0.750 Hz
# (the paper's 0.7-0.8 Hz).  The cylinders are taller (600 mm) so that a large release stays inside.
name: tus1_open_u
description: TUS1 rig - open U-tube, free oscillation after release (calibration case)

ambient: {pressure: 1.01325 bar, temperature: 20 degC}
liquid: {name: water, density: 998 kg/m^3, viscosity: 1.0 mPa*s}

columns:
  - name: main
    branches:
      - {name: left, diameter: 40 mm, cylinder_height: 600 mm, rest_level: 250 mm}
      - {name: right, diameter: 40 mm, cylinder_height: 600 mm, rest_level: 250 mm}
    segments:
      - {name: bend, length: 383 mm, diameter: 40 mm, minor_loss_k: 0.3}
    friction:
      dry_force: 0.02 N                 # nominal value (fitted by studies/calibrate_tus1.yaml)
      viscous_coefficient: 0.1 N*s/m    # nominal value (fitted)
      turbulent_coefficient: 0 N*s^2/m^2
    initial: {displacement: -80 mm, velocity: 0 m/s}   # left branch held 80 mm low, then released

simulation:
  poincare: {event: top, branch: left}
