"""The tracker's corrector loop as compiled C: chord-Newton steps on the active-set KKT system.

A tracked pose takes a few chord steps z <- z - U^-1 r(z) (:class:`~uvms_gym.planning.Linearization`),
each a residual evaluation plus numpy glue: gathering r from the residual's output, scattering
the active multipliers into its input, the matrix-vector step and the stopping test. In Python
that glue costs more than the compiled residual itself. Here the residual's generated C and a
small driver doing the whole loop share one library (cached, checked and loaded like every
generated function, :mod:`uvms_gym.codegen`), entered once per pose through ctypes. Without a C
compiler the tracker runs the same loop in numpy (:meth:`Linearization.chord`).
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen import compiled_library

__all__ = ["ChordLibrary", "chord_library"]

# Context layout (int64 slots) shared with the C driver below.
_SLOTS = ("P", "z", "mu_pos", "nmu", "sel", "b", "tol", "Uinv", "nz", "lam", "nlam", "out", "r", "iw", "w")

_DRIVER = r"""
#include <math.h>
#define UVMS_CHORD_MAX_ARG 64
/* One pose of the tracker's corrector (planning/_chord.py has the context layout).
   Returns k >= kmin, the chord steps taken, once every |r_i| <= tol_i; -1 if that has not
   happened after kmax steps; -2 on a non-finite residual; -3 if the residual fails. z holds the
   last iterate, out the residual's output at it. */
CASADI_SYMBOL_EXPORT long long uvms_chord(const long long* ctx, long long kmin, long long kmax) {
  const casadi_real* P = (const casadi_real*) ctx[0];
  casadi_real* z = (casadi_real*) ctx[1];
  const long long* mu_pos = (const long long*) ctx[2];
  long long nmu = ctx[3];
  const long long* sel = (const long long*) ctx[4];
  const casadi_real* b = (const casadi_real*) ctx[5];
  const casadi_real* tol = (const casadi_real*) ctx[6];
  const casadi_real* Uinv = (const casadi_real*) ctx[7];
  long long nz = ctx[8], nx = nz - nmu;
  casadi_real* lam = (casadi_real*) ctx[9];
  long long nlam = ctx[10];
  casadi_real* out = (casadi_real*) ctx[11];
  casadi_real* r = (casadi_real*) ctx[12];
  casadi_int* iw = (casadi_int*) ctx[13];
  casadi_real* w = (casadi_real*) ctx[14];
  const casadi_real* arg[UVMS_CHORD_MAX_ARG];
  casadi_real* res[UVMS_CHORD_MAX_ARG];
  long long i, j, k;
  int converged, finite;
  for (k = 0;; ++k) {
    for (i = 0; i < nlam; ++i) lam[i] = 0.0;
    for (i = 0; i < nmu; ++i) lam[mu_pos[i]] = z[nx + i];
    arg[0] = z;
    arg[1] = P;
    arg[2] = lam;
    res[0] = out;
    if (RESIDUAL(arg, res, iw, w, 0)) return -3;
    converged = 1;
    finite = 1;
    for (i = 0; i < nz; ++i) {
      r[i] = out[sel[i]] - b[i];
      if (!(fabs(r[i]) <= tol[i])) converged = 0;
      if (!isfinite(r[i])) finite = 0;
    }
    if (k >= kmin && converged) return k;
    if (!finite) return -2;
    if (k >= kmax) return -1;
    for (i = 0; i < nz; ++i) {
      const casadi_real* row = Uinv + i * nz;
      casadi_real s = 0.0;
      for (j = 0; j < nz; ++j) s += row[j] * r[j];
      z[i] -= s;
    }
  }
}
"""


class ChordLibrary:
    """The compiled residual (as a ``casadi.external``) and the chord driver of one library.

    Made only by :func:`chord_library`, as the opener :func:`~uvms_gym.codegen.open_library` hands
    the checked library to: both loads below open the private copy of the bytes that passed the check."""

    def __init__(self, path: Path, residual: ca.Function):
        self.path, self.name = path, residual.name()
        lib = ctypes.CDLL(str(path))
        self._run = lib.uvms_chord
        self._run.argtypes = (ctypes.c_void_p, ctypes.c_longlong, ctypes.c_longlong)
        self._run.restype = ctypes.c_longlong
        sz = [ctypes.c_longlong() for _ in range(4)]
        work = getattr(lib, f"{self.name}_work")
        work(*(ctypes.byref(s) for s in sz))
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (s.value for s in sz)
        if max(self.sz_arg, self.sz_res) > 64:
            raise ValueError(f"{self.name}: {self.sz_arg} arguments exceed the driver's 64")  # not damage: no rebuild
        self.n_out = residual.numel_out(0)
        self.n_lam = residual.numel_in(2)
        self.n_p = residual.numel_in(1)
        self._residual = ca.external(self.name, str(path))

    def residual(self) -> ca.Function:
        return self._residual

    def context(self, mu_pos, sel, b, tol, U_inv) -> _Context:
        return _Context(self, mu_pos, sel, b, tol, U_inv)


class _Context:
    """Buffers of one linearisation (active set, U^-1); ``run`` is one ctypes call."""

    def __init__(self, lib: ChordLibrary, mu_pos, sel, b, tol, U_inv):
        nz = int(sel.size)
        self._lib = lib
        self.P = np.zeros(lib.n_p)
        self.z = np.zeros(nz)
        self.out = np.zeros(lib.n_out)
        self._keep = {
            "mu_pos": np.ascontiguousarray(mu_pos, dtype=np.int64),
            "sel": np.ascontiguousarray(sel, dtype=np.int64),
            "b": np.ascontiguousarray(b, dtype=np.float64),
            "tol": np.ascontiguousarray(tol, dtype=np.float64),
            "Uinv": np.ascontiguousarray(U_inv, dtype=np.float64),
            "lam": np.zeros(lib.n_lam),
            "r": np.zeros(nz),
            "iw": np.zeros(max(1, lib.sz_iw), dtype=np.int64),
            "w": np.zeros(max(1, lib.sz_w)),
        }
        if self._keep["Uinv"].shape != (nz, nz):
            raise ValueError(f"U_inv: expected shape ({nz}, {nz}), got {self._keep['Uinv'].shape}")
        k = self._keep
        addr = {name: a.ctypes.data for name, a in k.items()}
        addr |= {"P": self.P.ctypes.data, "z": self.z.ctypes.data, "out": self.out.ctypes.data}
        addr |= {"nmu": k["mu_pos"].size, "nz": nz, "nlam": lib.n_lam}
        self._ctx = np.array([addr[s] for s in _SLOTS], dtype=np.int64)
        self._ctx_addr = self._ctx.ctypes.data

    @property
    def r(self) -> np.ndarray:
        return self._keep["r"]

    def run(self, z: np.ndarray, P: np.ndarray, kmin: int, kmax: int) -> int:
        """Chord steps from z at P (see the driver); the last iterate is in ``self.z``."""
        self.z[:] = z
        self.P[:] = P
        return int(self._lib._run(self._ctx_addr, kmin, kmax))


def chord_library(residual: ca.Function) -> ChordLibrary | None:
    """The residual's generated C plus the chord driver, compiled once and cached; None without a
    compiler or if the library cannot be built or loaded (then with one warning)."""
    name = residual.name()

    def write(tmp: str) -> Path:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(residual)
        cg.generate(tmp + os.sep)
        path = Path(tmp) / f"{name}.c"
        source = path.read_text(encoding="utf-8")
        path.write_text(source + f"\n#define RESIDUAL {name}\n" + _DRIVER, encoding="utf-8")
        return path

    def load(path: str) -> ChordLibrary:
        return ChordLibrary(Path(path), residual)

    try:
        return compiled_library(f"{name}_chord", write, load, fallback="the corrector loop in numpy")
    except ValueError:  # a residual too big for the driver: the numpy loop
        return None
