# TUS12a: adiabatic depressurisation of the buffer tank (6 bar, 2 L, no wall exchange) through a 3 mm
# discharge orifice.  Choked phase: isentropic closed form p/p0 = (1 + (gamma-1)/2 K t)^(-2 gamma/(gamma-1));
# subsonic phase down to the ambient: scipy integration of the tank ODE.
name: tus12a_blowdown_adiabatic
description: TUS12a adiabatic blowdown of the buffer tank through the discharge orifice
ambient: {pressure: 1.01325 bar, temperature: 20 degC}
gas: air
chambers:
  - name: tank
    volume: 2 L
    initial: {pressure: 6 bar, temperature: 20 degC}
valves:
  - {name: discharge, kind: orifice, from: tank, to: ambient, diameter: 3 mm, discharge_coefficient: 0.7}
simulation: {rtol: 1e-10, atol: 1e-12, t_end: 4 s, output_step: 10 ms}
