"""flpee_opt: model, verify, calibrate and optimise Free Liquid Piston Ericsson Engines."""

__version__ = "0.1.0"
