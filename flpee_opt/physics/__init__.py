"""The physical laws of the engine, each in one function, written for CasADi symbols and floats alike.

* :mod:`.smoothing`  - regularised sign, abs, ramp and square root with a width parameter
* :mod:`.geometry`   - circular cross-sections: area of a diameter and diameter of an area
* :mod:`.orifice`    - Saint-Venant-Wantzel compressible orifice flow with the choked limit; check-valve opening
* :mod:`.friction`   - dry, viscous and turbulent losses of a liquid column (wall friction laws, minor losses)
* :mod:`.column`     - momentum balance of a U column (effective mass, gravity, pressure force)
* :mod:`.gas_space`  - mass and energy balance of an open, variable-volume ideal-gas space; expansion power
* :mod:`.heat`       - wall heat exchange
"""
