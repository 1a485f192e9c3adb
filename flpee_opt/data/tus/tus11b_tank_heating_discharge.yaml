# TUS11 (with discharge): as TUS11a with a 1 mm discharge orifice to the ambient: the heating drives an
# outflow.  Reference: the tank ODE (mass and energy balance, sharp Saint-Venant-Wantzel law) integrated
# separately by scipy.
name: tus11b_tank_heating_discharge
description: TUS11 heating of the buffer tank driving a discharge flow
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
chambers:
  - name: tank
    volume: 2 L
    wall: {conductance: 1 W/K, temperature: 100 degC}
    initial: {pressure: 1.01325 bar, temperature: 20 degC}
valves:
  - {name: discharge, kind: orifice, from: tank, to: ambient, diameter: 1 mm, discharge_coefficient: 0.7}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 8 s, output_step: 20 ms}
