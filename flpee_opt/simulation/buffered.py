"""Numeric calls of CasADi Functions through bound buffers, for the simulator's many small calls.

A call ``f(x, u, p)`` from Python converts every argument to a ``DM`` and the result back to numpy:
about 70 us per call on the U-engine's root functions, whose evaluation takes 1.6 us, and about 80 us of
a short CVODES call's 250 us.  The simulator makes hundreds of such calls per cycle (integrator chunks,
crossing tests, event location): through buffers the cycle evaluator's median time on the 50 random
U-engine designs of ``benchmarks/pss_random_designs.py`` fell from 0.30 to 0.23 s (2026-12-18), with the
same periods and powers to the last bit.

:class:`BufferedFunction` binds float64 numpy arrays once to the inputs and outputs of the Function's
``FunctionBuffer`` (``casadi.Function.buffer``); a call copies the arguments into the input arrays,
evaluates, and returns copies of the outputs.  The values are those of the plain call (the same compiled
evaluation); a failing evaluation (e.g. CVODES) raises the same ``RuntimeError``.  Only dense inputs and
outputs are supported.  One buffer belongs to one caller at a time (not thread-safe); a pickled or copied
object rebuilds its buffer on first use.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


class BufferedFunction:
    """``function`` evaluated through a bound ``FunctionBuffer`` (module docstring).

    Call with positional arguments in the Function's input order, or by input name (inputs not given keep
    their last value, initially zero: e.g. an integrator's ``z0`` and adjoint seeds).  Returns one numpy
    array per output, shaped like it (a column vector as 1-D); one output is returned alone."""

    def __init__(self, function: ca.Function) -> None:
        for kind, n, sparsity in (("input", function.n_in(), function.sparsity_in),
                                  ("output", function.n_out(), function.sparsity_out)):
            for i in range(n):
                if not sparsity(i).is_dense():
                    raise ValueError(f"BufferedFunction: {kind} {i} of {function.name()!r} is sparse "
                                     f"({sparsity(i).nnz()} of {sparsity(i).numel()} entries); only dense "
                                     "inputs and outputs can be bound to buffers")
        self.function = function
        self._names = {function.name_in(i): i for i in range(function.n_in())}
        self._shapes = [(function.size1_out(i), function.size2_out(i)) for i in range(function.n_out())]
        self._bound: tuple[Any, Any, list[np.ndarray], list[np.ndarray]] | None = None

    def _bind(self) -> tuple[Any, Any, list[np.ndarray], list[np.ndarray]]:
        f = self.function
        buffer, evaluate = f.buffer()
        inputs = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        outputs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(inputs):
            buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(outputs):
            buffer.set_res(i, memoryview(r))
        self._bound = (buffer, evaluate, inputs, outputs)
        return self._bound

    def __call__(self, *args: Any, **named: Any) -> Any:
        _, evaluate, inputs, outputs = self._bound or self._bind()
        for i, value in enumerate(args):
            inputs[i][:] = np.ravel(value, order="F")
        for name, value in named.items():
            inputs[self._names[name]][:] = np.ravel(value, order="F")
        evaluate()
        # copies: the next call overwrites the buffers
        results = [r.reshape(shape, order="F").copy() if shape[1] > 1 else r.copy()
                   for r, shape in zip(outputs, self._shapes, strict=True)]
        return results[0] if len(results) == 1 else tuple(results)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_bound"] = None  # buffers hold raw pointers: rebuilt after unpickling
        return state


__all__ = ["BufferedFunction"]
