# TUS11 (closed): heating of the buffer tank.  A closed 2 L tank at ambient pressure and 20 degC, hot wall
# at 100 degC with conductance G.  Reference: T(t) = Tw + (T0 - Tw) exp(-G t / (m cv)), p = m r T / V.
name: tus11a_tank_heating
description: TUS11 heating of a closed buffer tank through its wall
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
chambers:
  - name: tank
    volume: 2 L
    wall: {conductance: 1 W/K, temperature: 100 degC}
    initial: {pressure: 1.01325 bar, temperature: 20 degC}   # temperature given: else it starts at the wall's
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 6 s, output_step: 20 ms}
