"""The verification on Pinocchio's C++ library: build (``uvms-gym build``) and load.

Every reported step is verified independently with the Pinocchio model. From Python most of that
cost is Python around a few Pinocchio calls, and the tracker pays it at every pose.
``_verify_ext.cpp`` runs the same algorithms on the same models (serialized from
the Python ones) and the same checks in C++. It needs a C++ compiler and the headers the pip
wheels carry (Pinocchio's and Boost's in ``pin``'s dependencies, Eigen's in ``cmeel-eigen``); it
is compiled only on request (``uvms-gym build``, run by ``make``), never on import, and without
it :func:`~uvms_gym.optim.verify.verify_configuration` uses the Python checks, which the tests
hold it to. ``UVMS_GYM_FAST_VERIFY=0`` turns it off. A cached kernel that fails its checks
(:mod:`uvms_gym.codegen`: its content, its key, and that nobody else can have written it) is never
loaded: the Python checks stand in, with one warning, until ``uvms-gym build`` rebuilds it. What is
loaded is a private copy of the bytes that passed, so a kernel swapped in after the check never runs.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import subprocess
import sysconfig
import tempfile
import weakref
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..codegen import build_library, check_library, library_key, library_path, load_prebuilt

__all__ = ["FastVerifier", "build", "needs_build", "available", "fast_verifier"]

SOURCE = Path(__file__).with_name("_verify_ext.cpp")
_NAME = "uvms_verify_ext"
# Pinocchio's own build defines these: its joint variant has more alternatives than Boost.MPL's default limit.
_DEFINES = (
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
)
N_OUT = 14  # checks before tau in the kernel's output (see _verify_ext.cpp)


def _enabled() -> bool:
    return os.environ.get("UVMS_GYM_FAST_VERIFY", "1").strip().lower() not in ("0", "false", "no", "off")


def _prefix() -> Path | None:
    """The cmeel prefix holding Pinocchio's headers and libraries (pip's ``pin``)."""
    for root in {
        sysconfig.get_paths()["purelib"],
        sysconfig.get_paths()["platlib"],
        str(Path(pin.__file__).parents[1]),
    }:
        prefix = Path(root) / "cmeel.prefix"
        if (prefix / "include" / "pinocchio").is_dir():
            return prefix
    return None


def _command() -> tuple[str | None, tuple[str, ...], tuple[str, ...], str]:
    """(C++ compiler, flags, libraries, what is missing ("" if nothing))."""
    cxx = next((c for c in (os.environ.get("CXX"), "c++", "g++", "clang++") if c and shutil.which(c)), None)
    prefix = _prefix()
    if prefix is None:
        return cxx, (), (), "Pinocchio's C++ headers (the cmeel prefix of pip's pin)"
    eigen = prefix / "include" / "eigen3"
    if not (eigen / "Eigen").is_dir():
        return cxx, (), (), "Eigen's headers (pip install cmeel-eigen)"
    if cxx is None:
        return None, (), (), "a C++ compiler (c++, g++ or clang++, or $CXX)"
    lib = prefix / "lib"
    flags = ("-O2", "-fPIC", "-shared", "-std=c++17", *_DEFINES, f"-I{eigen}", f"-I{prefix / 'include'}")
    libs = (f"-L{lib}", "-lboost_serialization", f"-Wl,-rpath,{lib}")
    return cxx, flags, libs, ""


def _source() -> bytes:
    # The Pinocchio version is part of the source, and so of the cache key: a new wheel rebuilds.
    return SOURCE.read_bytes() + f"\n// pinocchio {pin.__version__}\n".encode()


def build() -> Path:
    """Compile the kernel into the code-generation cache (once per source and Pinocchio version;
    again if the cached one fails its check); raises RuntimeError naming what
    is missing or what failed. The library returned has passed :func:`~uvms_gym.codegen.check_library`."""
    cxx, flags, libs, missing = _command()
    if missing or cxx is None:  # (no compiler is one of the things missing)
        raise RuntimeError(f"cannot build the C++ verification: missing {missing}")
    with tempfile.TemporaryDirectory(prefix="uvms_gym_ext_") as tmp:
        src = Path(tmp) / SOURCE.name
        src.write_bytes(_source())
        try:
            path = build_library(_NAME, src, cxx, flags, libs)
        except (OSError, subprocess.SubprocessError) as exc:
            raise RuntimeError(f"building the C++ verification failed: {exc}") from None
    _LIB.clear()  # load it on next use
    return path


def needs_build() -> bool:
    """Whether :func:`build` would compile the kernel now: everything it needs is there and the cache
    holds no kernel for this source and Pinocchio version passing its check (nothing is compiled)."""
    cxx, flags, libs, missing = _command()
    if missing or cxx is None:
        return False
    source, command = _source(), (*flags, *libs)
    return check_library(library_path(_NAME, source, command), library_key(_NAME, source, command)) is not None


def _library_file() -> Path | None:
    """The built kernel, if it is in the cache (nothing is compiled or checked here)."""
    found = _library_and_key()
    return None if found is None else found[0]


def _library_and_key() -> tuple[Path, str] | None:
    """The built kernel and the key it must have been built for (:func:`~uvms_gym.codegen.library_key`),
    if it is in the cache this process trusts (:func:`~uvms_gym.codegen.library_dir`)."""
    _, flags, libs, missing = _command()
    if missing:
        return None
    source, command = _source(), (*flags, *libs)
    path = library_path(_NAME, source, command)
    return (path, library_key(_NAME, source, command)) if path.exists() else None


def _bind(path: str) -> ctypes.CDLL:
    """The kernel at ``path`` with its entry points typed (the opener of a checked library)."""
    lib = ctypes.CDLL(path)
    lib.uvms_verifier_new.restype = ctypes.c_void_p
    lib.uvms_verifier_new.argtypes = (
        ctypes.c_char_p,
        ctypes.c_long,
        ctypes.c_char_p,
        ctypes.c_long,
        ctypes.c_long,
        ctypes.c_void_p,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_void_p,
    )
    lib.uvms_verifier_free.argtypes = (ctypes.c_void_p,)
    lib.uvms_verify.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_void_p)
    lib.uvms_verify.restype = ctypes.c_int
    return lib


_LIB: list = []


def _load() -> ctypes.CDLL | None:
    """The kernel, once per process; None when not built or disabled, and (after one warning) when
    the cached library fails its check or will not load: it is never rebuilt here, only by
    :func:`build`."""
    if not _LIB:
        found = _library_and_key() if _enabled() else None
        fallback = "the Python checks (`uvms-gym build` rebuilds it)"
        _LIB.append(None if found is None else load_prebuilt(found[0], _bind, fallback, key=found[1]))
    return _LIB[0]


def available() -> bool:
    """True when the C++ verification is built and enabled."""
    return _load() is not None


class FastVerifier:
    """The kernel bound to one :class:`~uvms_gym.models.PinocchioModel` and its limits."""

    def __init__(self, lib: ctypes.CDLL, model, lim):
        spec = model.spec
        n, p = spec.n_joints, spec.n_thrusters
        self.n, self.p, self._lib = n, p, lib
        blobs = [m.saveToString().encode() for m in (model.model, model.buoyancy_model)]
        frames = np.array(model.frame_ids(lim.frames), dtype=np.int64)
        limits = np.concatenate(
            [
                lim.q_lo,
                lim.q_hi,
                lim.torque_lo,
                lim.torque_hi,
                lim.u_lo,
                lim.u_hi,
                lim.wrench_lo,
                lim.wrench_hi,
                lim.attitude_lo,
                lim.attitude_hi,
                lim.hull_min_l,
                lim.hull_max_l,
                np.asarray(lim.tcm, float).ravel(),
                np.asarray(lim.arm_points, float).ravel(),
            ]
        ).astype(np.float64)
        m = lim.arm_points.shape[0]
        handle = lib.uvms_verifier_new(
            blobs[0],
            len(blobs[0]),
            blobs[1],
            len(blobs[1]),
            int(model.ee_frame),
            frames.ctypes.data,
            n,
            p,
            m,
            limits.ctypes.data,
        )
        if not handle:
            raise RuntimeError("the C++ verification could not load the Pinocchio model")
        self._handle = ctypes.c_void_p(handle)
        self._in = np.zeros(6 + n + 2 + 6 + p + 3 + 3 + 4)
        self._out = np.zeros(N_OUT + 6 + n)
        self._in_addr, self._out_addr = self._in.ctypes.data, self._out.ctypes.data
        self._no_u, self._no_scene = np.zeros(p), np.zeros(4)

    def __del__(self):
        handle = getattr(self, "_handle", None)
        if handle is not None and self._lib is not None:
            self._lib.uvms_verifier_free(handle)

    def run(
        self,
        eta,
        q,
        lam,
        pose,
        u,
        a_f,
        a_mu,
        scene_limits: tuple[float, float, float, float] | None,
        allocation: bool,
        fix_roll_pitch: bool,
    ) -> np.ndarray:
        """The kernel's outputs (a view: copy what you keep); inputs validated by the caller.

        ``scene_limits``: (panel limit x, seabed limit z, arm-hull clearance, panel plane x), None without
        a scene.
        """
        parts = (
            eta,
            q,
            lam,
            pose,
            self._no_u if u is None else u,
            a_f,
            a_mu,
            self._no_scene if scene_limits is None else scene_limits,
        )
        np.concatenate(parts, out=self._in)
        flags = (scene_limits is not None) | (bool(allocation) << 1) | (bool(fix_roll_pitch) << 2)
        self._lib.uvms_verify(self._handle, self._in_addr, flags, self._out_addr)
        return self._out


# This module's kernels, one per PinocchioModel (weakly keyed: they go with the model).
_VERIFIERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def fast_verifier(model, lim) -> FastVerifier | None:
    """The model's kernel (made once per model), or None when it is not built or disabled."""
    cached = _VERIFIERS.get(model)
    if cached is not None and cached[0] is lim:
        return cached[1]
    lib = _load()
    fv = None
    if lib is not None:
        try:
            fv = FastVerifier(lib, model, lim)
        except RuntimeError:
            fv = None
    _VERIFIERS[model] = (lim, fv)
    return fv


@contextlib.contextmanager
def using(model, lim, verifier: FastVerifier | None):
    """Verify ``model``'s points with ``verifier`` inside the block (None: the Python checks)."""
    saved = _VERIFIERS.get(model)
    _VERIFIERS[model] = (lim, verifier)
    try:
        yield
    finally:
        if saved is None:
            _VERIFIERS.pop(model, None)
        else:
            _VERIFIERS[model] = saved
