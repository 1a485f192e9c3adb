"""Bad input at the command line: option checks, the error format and the exit codes of every ``flpee`` command.

Exit codes: 0 success; 1 the run failed (solver status and a hint, a verification case failed, an unexpected
error); 2 bad input (an option, a path, an engine, study or record file); 130 interrupted.

Errors have the format of engine-file errors (``flpee_opt.config.ModelError``): a title line, then one line
per problem naming the option or field, what is allowed and the offending value::

    error: invalid options of flpee pss:
      - --degree: must be between 1 and 9 (got 99)
      - --out: is an existing file, expected a folder (got 'results.txt')

A command module checks its options with an :class:`Options` collector and raises at the end, so that all
problems are reported at once::

    opts = Options("flpee validate")
    model = opts.input_file("MODEL", model, "an engine file (YAML)")
    count = opts.integer("--count", count, ge=1)
    opts.conflict(a and b, "--a", "--b", "give one of them, not both")
    opts.done()  # raises InputError when anything was wrong

:class:`InputError` leads to exit code 2 and :class:`SolverFailure` to exit code 1 wherever they are raised
inside a command; :func:`input_errors` lists the exception types of the package that are bad input.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

#: A folder given as ``--out`` is an earlier result (which flpee may replace) when it holds one of these files and
#: only files with the suffixes below (no sub-folders).  Commands that write other kinds of files add them here.
RESULT_MARKERS = ("summary.json", "run.json", "calibration.json", "validation.json")
RESULT_SUFFIXES = (".json", ".csv", ".png", ".yaml", ".md")


class InputError(ValueError):
    """Bad input at the command-line boundary (exit code 2).  ``problems`` are (option or field, message, value)
    triples; the message of the error names each of them, in the format of engine-file errors."""

    def __init__(self, problems: Sequence[tuple[str, str, Any]] | str, title: str = "invalid options"):
        if isinstance(problems, str):
            problems = [("", problems, _NO_VALUE)]
        self.problems = list(problems)
        self.title = title
        super().__init__(self.format())

    def format(self) -> str:
        lines = [f"{self.title}:"]
        for name, message, value in self.problems:
            shown = "" if value is _NO_VALUE else f" (got {_show(value)})"
            lines.append(f"  - {name}: {message}{shown}" if name else f"  - {message}{shown}")
        return "\n".join(lines)


class SolverFailure(RuntimeError):
    """A run that failed (exit code 1): the solver's ``status`` and a ``hint`` of what to try."""

    def __init__(self, message: str, status: str | None = None, hint: str | None = None):
        self.status, self.hint = status, hint
        text = message + (f" (status: {status})" if status else "") + (f"\n  hint: {hint}" if hint else "")
        super().__init__(text)


class _NoValue:
    def __repr__(self) -> str:  # pragma: no cover - never shown
        return "<no value>"


NO_VALUE = _NoValue()  #: the value of a problem that has none to show
_NO_VALUE = NO_VALUE


def _show(value: Any) -> str:
    if isinstance(value, Path):
        return repr(str(value))
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return repr(value)


def input_errors() -> tuple[type[BaseException], ...]:
    """The exception types of the package that mean bad input (exit code 2): option, engine, unit, record,
    calibration-study, design-space and design-study errors (``DesignError``, whose subclass ``StudyFileError``
    is a bad design-study file).  The optional packages are imported lazily so that this stays cheap."""
    from .config import ModelError
    from .design.space import DesignError
    from .units import UnitError

    kinds: list[type[BaseException]] = [InputError, ModelError, UnitError, DesignError]
    try:
        from .calibration.records import RecordError
        from .calibration.study import StudyError

        kinds += [RecordError, StudyError]
    except ImportError:  # pragma: no cover - only while the calibration package is incomplete
        pass
    return tuple(kinds)


def os_error_message(exc: OSError | UnicodeDecodeError) -> str:
    """One line for a file that cannot be read or written (missing, a folder, no permission, not text)."""
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text (binary?): {exc.reason} at byte {exc.start}"
    name = exc.filename if exc.filename is not None else ""
    reason = exc.strerror or type(exc).__name__
    return f"{str(name)!r}: {reason.lower()}" if name else reason.lower()


# --------------------------------------------------------------------------------------------------
# checks of single values: each returns the problem (a message) or None
# --------------------------------------------------------------------------------------------------
def number_problem(value: float, gt: float | None = None, ge: float | None = None,
                   lt: float | None = None, le: float | None = None) -> str | None:
    """What is wrong with ``value`` for the bounds given (non-finite numbers never pass), or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "must be a number"
    if not math.isfinite(value):
        return "must be a finite number"
    low = f"> {gt:g}" if gt is not None else f">= {ge:g}" if ge is not None else None
    high = f"< {lt:g}" if lt is not None else f"<= {le:g}" if le is not None else None
    ok = ((gt is None or value > gt) and (ge is None or value >= ge)
          and (lt is None or value < lt) and (le is None or value <= le))
    if ok:
        return None
    if ge is not None and le is not None:
        return f"must be between {ge:g} and {le:g}"
    return "must be " + " and ".join(b for b in (low, high) if b)


def input_file_problem(path: Path, what: str = "a file") -> str | None:
    """What keeps ``path`` from being read as a text input file (missing, a folder, unreadable, binary), or None.
    ``what`` names the file expected, with its article: ``"an engine file (YAML)"``."""
    if not path.exists():
        parent = path.parent
        hint = "" if parent.is_dir() else f"; the folder {str(parent)!r} does not exist either"
        return f"no such file, expected {what}{hint}"
    if path.is_dir():
        return f"is a folder, expected {what}"
    if not os.access(path, os.R_OK):
        return f"is not readable (permission denied), expected {what}"
    try:
        with path.open("rb") as fh:
            head = fh.read(65536)
    except OSError as exc:
        return f"cannot be read ({os_error_message(exc)}), expected {what}"
    if b"\0" in head:
        return f"is not a text file (binary data), expected {what}"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.end < len(head) - 4:  # a multi-byte character cut at the end of the head is fine
            return f"is not UTF-8 text (binary?), expected {what}"
    return None


def _existing_ancestor(path: Path) -> Path:
    for parent in [path, *path.parents]:
        if parent.exists():
            return parent
    return Path(".")


def output_dir_problem(path: Path) -> str | None:
    """What keeps ``path`` from being created or used as a result folder (a file, under a file, not
    writable), or None.  Whether an existing folder may be replaced is :mod:`flpee_opt.results`' concern."""
    if str(path).strip() == "":
        return "must not be empty"
    if path.exists() and not path.is_dir():
        return "is an existing file, expected a folder"
    base = _existing_ancestor(path)
    if not base.is_dir():
        return f"{str(base)!r} is a file, so no folder can be created under it"
    if not os.access(base, os.W_OK | os.X_OK):
        return f"cannot write in {str(base)!r} (permission denied)"
    return None


def output_file_problem(path: Path) -> str | None:
    """What keeps ``path`` from being written as a file (a folder, under a file, not writable), or None."""
    if str(path).strip() == "":
        return "must not be empty"
    if path.is_dir():
        return "is a folder, expected a file name"
    base = _existing_ancestor(path.parent)
    if not base.is_dir():
        return f"{str(base)!r} is a file, so no folder can be created under it"
    if not os.access(base, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        return f"cannot write {str(path)!r} (permission denied)"
    return None


# --------------------------------------------------------------------------------------------------
# the collector
# --------------------------------------------------------------------------------------------------
class Options:
    """Collects the problems of a command's options; :meth:`done` raises one :class:`InputError` listing all.

    Each check returns the value (converted where it says so) so that it can be used inline; a value that
    failed its check is returned unchanged (the command stops at :meth:`done` anyway).
    """

    def __init__(self, command: str):
        self.command = command
        self.problems: list[tuple[str, str, Any]] = []

    def problem(self, name: str, message: str, value: Any = _NO_VALUE) -> None:
        self.problems.append((name, message, value))

    def number(self, name: str, value: float | None, *, gt: float | None = None, ge: float | None = None,
               lt: float | None = None, le: float | None = None, why: str = "") -> Any:
        """A finite number within the bounds (None passes: the option was not given)."""
        if value is not None:
            message = number_problem(value, gt, ge, lt, le)
            if message:
                self.problem(name, message + (f" ({why})" if why else ""), value)
        return value

    integer = number  # click already made it an int; the bounds and finiteness are the same checks

    def choice(self, name: str, value: str | None, allowed: Iterable[str], case_sensitive: bool = False) -> Any:
        """One of ``allowed`` (returned spelled as in ``allowed``)."""
        if value is None:
            return None
        allowed = list(allowed)
        for option in allowed:
            if value == option or (not case_sensitive and value.lower() == option.lower()):
                return option
        self.problem(name, f"unknown value (allowed: {', '.join(allowed)})", value)
        return value

    def quantity(self, name: str, value: str | float | None, dimension: str, **bounds: float) -> Any:
        """A number with a unit (``"250 degC"``) of ``dimension`` (a key of ``flpee_opt.units.SI_UNITS``),
        returned in SI; ``bounds`` (``gt``, ``ge``, ``lt``, ``le``) in SI."""
        from .units import UnitError, to_si

        if value is None:
            return None
        try:
            si = to_si(value, dimension)
        except UnitError as exc:
            self.problem(name, str(exc), value)
            return value
        self.number(name, si, **bounds)
        return si

    def input_file(self, name: str, path: Path | None, what: str = "a file") -> Path | None:
        return self._path(name, path, lambda p: input_file_problem(p, what))

    def output_dir(self, name: str, path: Path | None) -> Path | None:
        return self._path(name, path, output_dir_problem)

    def output_file(self, name: str, path: Path | None) -> Path | None:
        return self._path(name, path, output_file_problem)

    def _path(self, name: str, path: Path | None, problem_of) -> Path | None:
        """``path`` as given; the problem ``problem_of(path)`` finds with it (a message or ''), if any, noted."""
        if path is not None:
            message = problem_of(Path(path))
            if message:
                self.problem(name, message, Path(path))
        return path

    def conflict(self, condition: Any, first: str, second: str, message: str = "") -> None:
        """``first`` and ``second`` given together although they contradict each other."""
        if condition:
            self.problem(f"{first} and {second}", message or "contradict each other: give one of them, not both")

    def requires(self, given: Any, name: str, needed: str, message: str = "") -> None:
        """``name`` was given but only applies together with ``needed``."""
        if given:
            self.problem(name, message or f"only applies with {needed}")

    def done(self) -> None:
        if self.problems:
            raise InputError(self.problems, f"invalid options of {self.command}")
