# TUS13: expansion of the buffer tank into the discharge valve with strong wall exchange.  The gas left in
# the tank expands isothermally: p/m stays r T_wall / V (polytropic exponent n = 1), and the wall must
# supply the heat Q = V (p0 - p) (first law of the open tank at constant temperature: the outflowing
# enthalpy cp T dm exceeds the internal-energy loss cv T dm by r T dm).  Checked over the choked phase,
# where p(t) = p0 exp(-K t) is closed form.
name: tus13_isothermal_expansion
description: TUS13 isothermal expansion of the buffer tank into the discharge valve
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
chambers:
  - name: tank
    volume: 5 L
    wall: {conductance: 20000 W/K, temperature: 20 degC}
    initial: {pressure: 4 bar, temperature: 20 degC}
valves:
  - {name: discharge, kind: orifice, from: tank, to: ambient, diameter: 4 mm, discharge_coefficient: 0.7}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 3 s, output_step: 10 ms}
