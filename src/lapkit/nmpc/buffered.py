"""CasADi functions called on numpy arrays without conversion (``Function.buffer``).

Calling a ``casadi.Function`` with numpy arguments converts each to a ``DM`` (≈ 20 µs per
argument plus ≈ 0.07 µs per entry, measured) and each result back; through the buffer
interface the function reads and writes numpy memory directly (≈ 3 µs a call). The
controller's hot path (lookahead, stage Newton, linearisation, QP) makes a few dozen such calls
per control step, so this is most of its Python overhead.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``fn`` evaluated in place on numpy memory. Arguments are anything ``np.asarray``
    takes with the input's number of nonzeros (matrices in column-major order, as CasADi
    stores them; a 2-D numpy array is flattened in that order); results are 1-D arrays of
    each output in column-major order, dense (a sparse output's structural zeros filled in;
    :meth:`__call__` returns copies, so they outlive the next call)."""

    def __init__(self, fn: ca.Function, *, fresh_memory: bool = False) -> None:
        self.fn = fn
        #: a new buffer (a new memory of the function) for every evaluation: solvers keep
        #: state in their memory (HPIPM through one reused buffer answered a QP differently
        #: depending on the previous one, measured); creating one costs ≈ 10 µs
        self.fresh_memory = fresh_memory
        self._buf, self._eval = fn.buffer()
        self._nnz_in = [fn.nnz_in(i) for i in range(fn.n_in())]
        self._in = [np.zeros(n) for n in self._nnz_in]
        self._nz = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        #: sparse outputs: the column-major positions of their nonzeros in the dense array
        self._scatter: list[np.ndarray | None] = []
        for i in range(fn.n_out()):
            sp = fn.sparsity_out(i)
            if sp.is_dense():
                self._scatter.append(None)
            else:
                rows, cols = (np.asarray(v) for v in sp.get_triplet())
                self._scatter.append(cols * sp.size1() + rows)
        self._out = [nz if sc is None else np.zeros(fn.numel_out(i))
                     for i, (nz, sc) in enumerate(zip(self._nz, self._scatter, strict=True))]
        self._bind()

    def _bind(self) -> None:
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self._nz):
            self._buf.set_res(i, memoryview(a))

    def set(self, i: int, value) -> None:
        """Argument ``i`` (copied into the bound input memory)."""
        v = np.asarray(value, dtype=float)
        if v.ndim > 1:
            v = v.ravel(order="F")
        self._in[i][:] = v

    def evaluate(self) -> list[np.ndarray]:
        """Evaluate on the arguments set; the results are the bound output arrays (views:
        overwritten by the next evaluation)."""
        if self.fresh_memory:
            self._buf, self._eval = self.fn.buffer()
            self._bind()
        self._eval()
        if self._buf.ret() != 0:
            raise RuntimeError(f"{self.fn.name()}: evaluation failed")
        for nz, sc, out in zip(self._nz, self._scatter, self._out, strict=True):
            if sc is not None:
                out[sc] = nz
        return self._out

    def __call__(self, *args) -> list[np.ndarray]:
        for i, a in enumerate(args):
            self.set(i, a)
        return [o.copy() for o in self.evaluate()]

    def stats(self) -> dict:
        """The function's statistics of the last evaluation (solvers: status, iterations)."""
        return self._buf.stats()

    def shape_out(self, i: int) -> tuple[int, int]:
        return self.fn.size_out(i)
