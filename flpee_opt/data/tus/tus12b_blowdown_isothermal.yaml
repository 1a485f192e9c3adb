# TUS12b: isothermal depressurisation: as TUS12a with a strong wall exchange at the initial temperature
# (G / (m cv) ~ 1000/s against a blowdown rate ~ 0.5/s).  Choked phase: p = p0 exp(-K t); subsonic phase:
# scipy integration of the tank ODE (with the same finite wall conductance).
name: tus12b_blowdown_isothermal
description: TUS12b isothermal blowdown of the buffer tank through the discharge orifice
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
chambers:
  - name: tank
    volume: 2 L
    wall: {conductance: 10000 W/K, temperature: 20 degC}
    initial: {pressure: 6 bar, temperature: 20 degC}
valves:
  - {name: discharge, kind: orifice, from: tank, to: ambient, diameter: 3 mm, discharge_coefficient: 0.7}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 5 s, output_step: 10 ms}
