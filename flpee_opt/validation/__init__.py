"""Experimental validation of running engines (see docs/validation.md): the paper's indicators (frequency,
stroke, end-stroke positions, chamber pressures, rate of pressure rise, delivered power) computed by the
same code from a record and from the model's prediction of it, their errors against the measured engine's
cycle-to-cycle scatter, overlays in the paper's style and a report.

* :mod:`.indicators` - the indicator definitions (one sampled signal in, values with per-cycle scatter out)
* :mod:`.prediction` - the model's prediction of a record: periodic cycle or transient, sensor model
* :mod:`.study`      - study files, the comparison (:func:`compare`) and :func:`validate`
* :mod:`.report`     - ``report.md``, ``validation.json`` and the figures
* :mod:`.command`    - ``flpee validate STUDY.yaml --out DIR [--params FILE]``
* :mod:`.examples`   - the synthetic running-engine records of the shipped studies and tests
"""

from __future__ import annotations

from .indicators import Indicator, IndicatorError  # noqa: F401
from .study import (  # noqa: F401
    DEFAULT_TOLERANCES,
    RecordValidation,
    ValidationResult,
    ValidationStudyError,
    compare,
    load_study,
    validate,
)


def validate_command(study_path: str, out_dir: str, params: list[str] | None = None) -> int:
    """``flpee validate``: see :func:`flpee_opt.validation.command.validate_command`."""
    from .command import validate_command as _run

    return _run(study_path, out_dir, params)
