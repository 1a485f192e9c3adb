"""Helpers shared by the benchmark scripts: the code version measured and a wall-time limit per run."""

from __future__ import annotations

import contextlib
import signal
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def code_version() -> str:
    """git commit of the checkout and whether flpee_opt has uncommitted changes (the code measured)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "flpee_opt"], cwd=ROOT, capture_output=True,
                               text=True, check=True).stdout.rstrip("\n")
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return head + (" + uncommitted changes in flpee_opt: " + ", ".join(line[3:] for line in dirty.splitlines())
                   if dirty else "")


class TimeLimit(Exception):
    """A run exceeded its wall-time limit."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise ``TimeLimit`` in the main thread after ``seconds`` of wall time (SIGALRM)."""
    def handler(signum, frame):
        raise TimeLimit(f"exceeded the wall-time limit of {seconds:g} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
