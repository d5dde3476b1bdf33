"""A CasADi function (here ``nlpsol``) called through CasADi's ``Function.buffer``: numpy memory in and out.

``solver(**args)`` converts every numpy vector to a ``DM`` and every output back (SWIG
typemaps, about 0.1 ms per vector of 1200 numbers, measured: 1.2 ms of a warm call of the
N = 200 shooting NLP, with its 8 inputs and 5 vector outputs).  ``Function.buffer()`` instead
points CasADi at the arrays' memory and evaluates in place (about 2 microseconds of overhead).
The buffer keeps one memory object: its stats' call counts and times (``n_call_*``,
``t_proc_*``) add up over the calls; the per-call fields (``return_status``, ``success``,
``iter_count``, ``iterations``) are the last call's.  A lock keeps the shared buffer to one
call at a time (threaded workers).
"""

from __future__ import annotations

import threading
import time

import casadi as ca
import numpy as np


class Buffered:
    """``fn`` with numpy arguments and results by name: each the nonzeros of the input or output, in
    CasADi's (column-major) order."""

    def __init__(self, fn: ca.Function):
        self.function, (self._buffer, self._run), self._lock = fn, fn.buffer(), threading.Lock()
        self._in = [(fn.name_in(i), fn.nnz_in(i)) for i in range(fn.n_in())]
        self._out = [(fn.name_out(i), fn.nnz_out(i)) for i in range(fn.n_out())]

    def __call__(self, args: dict) -> tuple[dict, dict, float]:
        """(results by output name, stats, wall time of the call in s) for ``args`` by input name.

        A missing input is CasADi's default for it (an nlpsol's lbx: -inf); a scalar is broadcast; any
        other size than the input's is refused (the buffer reads exactly that many numbers)."""
        arrays = []
        for i, (name, n) in enumerate(self._in):
            a = np.asarray(args.get(name, self.function.default_in(i)), dtype=float).ravel()
            a = np.full(n, a[0]) if a.size == 1 and n != 1 else np.ascontiguousarray(a)
            if a.size != n:
                raise ValueError(f"{name} has {a.size} numbers, {self.function.name()} takes {n}")
            arrays.append(a)
        out = {name: np.empty(n) for name, n in self._out}
        with self._lock:
            for i, a in enumerate(arrays):
                self._buffer.set_arg(i, memoryview(a))
            for i, a in enumerate(out.values()):
                self._buffer.set_res(i, memoryview(a))
            start = time.perf_counter()
            self._run()
            wall = time.perf_counter() - start
            return out, dict(self._buffer.stats()), wall
