"""The compiled step of the reduced four-bar (_reduced_kernel.c), loaded with ctypes.

:class:`ReducedKernel` holds, for one ReducedFourBarModel, the C view of its tensors
(``ldk_model`` of _reduced_kernel.c) and runs there what ReducedIntegrator.step and
ReducedFourBarModel.outputs do in Python, with the same arithmetic up to rounding (the order of
summation, a few quantities evaluated otherwise: _reduced_kernel.c's header; tests/test_reduced_kernel.py:
~1e-13 relative); ``advancer`` (ldk_advance) takes an internal
step, its step-mean crank torque and the outputs at its end in one call, sharing the crank states'
matrices (an angle cache of the last few crank angles' parts: the same bits). The Python code stays the
reference and the fallback: the kernel covers the FMU's configurations (kinetostatic or no
geometric stiffness; constant, parabolic/identified or exponential loss factor; either
reading, either iteration; with or without static condensation); any failure inside it (a non-finite state, a loss factor <= 0,
a singular matrix, more than 16 squarings) makes the caller re-take the step in Python, which
gives the exact messages and exceptions.

The library: ``_reduced_kernel-<hash>.so`` beside this module (the FMU ships it, built by
build/build.py), else compiled once from the C source with the system's C compiler ($CC, cc,
gcc or clang) into a cache folder ($LINKDAMP_KERNEL_CACHE, else the user's cache folder or the
temporary folder); <hash> is that of the source and the compiler's options (CFLAGS, AVX2_FLAGS), so a stale
library is never loaded. On x86-64 the library carries the kernel twice: as CFLAGS build it (SSE2, every
x86-64 processor) and with AVX2_FLAGS (the same operations in the same order, no fused multiply-add: the same
bits in fewer instructions), the second's functions named ``ldk_*_avx2``; the loaded library calls those
where the processor has AVX2 (``ldk_cpu_avx2``; the environment variable LINKDAMP_KERNEL=sse2 keeps the
first). If neither works, or the environment variable LINKDAMP_KERNEL is "python",
the models run the Python code and say why once on the "linkdamp" logger (warning; info for the
explicit choice).
"""
from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import os
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..damping import ConstantLoss, ExponentialLoss, ParabolicLoss
from ..kinematics import CrankMotion, PolynomialCrankMotion

__all__ = ["ReducedKernel", "load_library", "declare", "library_name", "compile_library", "unsupported", "ENV_VAR",
           "CACHE_VAR", "SOURCE", "CFLAGS", "AVX2_FLAGS", "KernelLibrary", "COMPILED_MOTIONS"]

#: the crank motions the compiled kernel evaluates (its crank_at: PolynomialCrankMotion.state's arithmetic)
COMPILED_MOTIONS = (CrankMotion, PolynomialCrankMotion)

log = logging.getLogger("linkdamp")

SOURCE = Path(__file__).with_name("_reduced_kernel.c")
ENV_VAR = "LINKDAMP_KERNEL"          # "python": do not use the compiled kernel; "sse2": not its AVX2 variant
CACHE_VAR = "LINKDAMP_KERNEL_CACHE"  # folder for a library compiled at run time
STATUS_OK, STATUS_NOT_CONVERGED = 0, 1
OUTPUT_KEYS = ("coupler_mid_strain", "rocker_mid_strain", "coupler_mid_strain_axial", "coupler_mid_strain_bending",
               "rocker_mid_strain_axial", "rocker_mid_strain_bending", "coupler_mid_deflection",
               "rocker_mid_deflection", "crank_angle", "rocker_angle", "crank_torque")
_MAX_SQUARINGS = 16    # Phi kept for at most 16 squarings (_reduced_kernel.c)


class _Model(ctypes.Structure):
    """ldk_model of _reduced_kernel.c."""

    _fields_ = ([(name, ctypes.c_int) for name in ("r", "n_el", "ng", "law", "reading", "stiffness", "harmonics",
                                                   "omega_grid", "iteration", "max_passes", "kc", "np", "nc",
                                                   "nz_c", "nz_r", "nz_t")]
                + [("law_c", ctypes.c_double * 3)]
                + [(name, ctypes.c_double) for name in ("half_h", "omega_value", "tol", "crank", "coupler",
                                                        "rocker", "frame")]
                + [(name, ctypes.c_void_p) for name in ("tri", "T_mkc", "Tp", "TG", "axial_f", "SP", "cw",
                                                        "out_c", "out_r", "omega_nodes", "coef", "scale", "work", "keep",
                                                        "g_turns", "mkc0", "z_cols", "z_out")]
                + [("reuse_tol", ctypes.c_double), ("expo_keys", ctypes.c_void_p), ("SPt", ctypes.c_void_p)])


# the compiler's options: ISO C99 (no contraction into fused multiply-adds: the same bits as the separate
# operations), unrolled loops (fewer instructions in the short loops of the small matrices; the same
# operations in the same order)
CFLAGS = ("-O3", "-funroll-loops", "-std=c99", "-fPIC", "-shared")
#: the options of the library's second build of the kernel on x86-64 (its functions renamed ldk_*_avx2): AVX2's
#: three-operand instructions with unaligned memory operands, no fused multiply-add (-mfma is not given, and
#: ISO C forbids contraction): each operation the same as in the SSE2 build
AVX2_FLAGS = ("-mavx2",)
AVX2_SUFFIX = "_avx2"


def _x86_64() -> bool:
    return platform.machine().lower() in ("x86_64", "amd64")


def _recipe() -> str:
    return " ".join(CFLAGS) + (" | " + " ".join(AVX2_FLAGS) if _x86_64() else "")


def library_name(source: bytes | None = None) -> str:
    """_reduced_kernel-<first 16 hex digits of the sha256 of the source (default: SOURCE's) and the compiler's
    options>.so."""
    digest = hashlib.sha256((SOURCE.read_bytes() if source is None else source) + _recipe().encode()).hexdigest()
    return f"_reduced_kernel-{digest[:16]}.so"


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def compile_library(out_dir: Path, defines: tuple = ()) -> Path:
    """Compile SOURCE into out_dir/library_name() (atomically); returns the path. RuntimeError if it fails.
    defines: further -D options (the tests' variants of the build; the name is then not the hash's)."""
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, cc, gcc, clang)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / (library_name() if not defines else f"_reduced_kernel-{'-'.join(defines)}.so")
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    dflags = [f"-D{d}" for d in defines]
    try:
        extra = []
        with tempfile.TemporaryDirectory(dir=out_dir) as work:
            if _x86_64() and not defines:
                try:
                    extra = [_avx2_object(cc, Path(work))]
                except RuntimeError as exc:     # the SSE2 build alone (the same bits, more instructions)
                    log.info(f"linkdamp: the kernel's AVX2 variant is not built ({exc})")
            run = subprocess.run([cc, *CFLAGS, *dflags, "-o", tmp, str(SOURCE), *extra, "-lm"],
                                 capture_output=True, text=True)
        if run.returncode != 0:
            raise RuntimeError(f"{cc} failed on {SOURCE.name}: {run.stderr.strip()[:500]}")
        os.replace(tmp, target)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _avx2_object(cc: str, work: Path) -> str:
    """SOURCE compiled with AVX2_FLAGS into an object whose defined global symbols (ldk_*) carry AVX2_SUFFIX."""
    obj = work / "avx2.o"
    flags = [f for f in CFLAGS if f != "-shared"]
    run = subprocess.run([cc, *flags, *AVX2_FLAGS, "-c", "-o", str(obj), str(SOURCE)], capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"{cc} {' '.join(AVX2_FLAGS)} failed: {run.stderr.strip()[:300]}")
    tools = [shutil.which(t) for t in ("nm", "objcopy")]
    if None in tools:
        raise RuntimeError("nm or objcopy not found")
    run = subprocess.run([tools[0], "-g", "--defined-only", "-P", str(obj)], capture_output=True, text=True)
    names = [line.split()[0] for line in run.stdout.splitlines() if line.split()[0].startswith("ldk_")]
    if run.returncode != 0 or "ldk_advance" not in names:
        raise RuntimeError(f"nm found no kernel functions in the AVX2 object: {run.stderr.strip()[:300]}")
    run = subprocess.run([tools[1], *(f"--redefine-sym={n}={n}{AVX2_SUFFIX}" for n in names), str(obj)],
                         capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"objcopy failed: {run.stderr.strip()[:300]}")
    return str(obj)


class KernelLibrary(ctypes.CDLL):
    """The kernel's library (ctypes.CDLL): each function its AVX2 variant (the name with AVX2_SUFFIX) where the
    library has one, the processor has AVX2 and ``avx2`` is true (default: unless LINKDAMP_KERNEL is "sse2");
    avx2=True on a processor without AVX2 takes the first (its instructions would fault there)."""

    def __init__(self, path, avx2: bool | None = None):
        super().__init__(str(path))
        has = (self._has("ldk_cpu_avx2") and self._has("ldk_advance" + AVX2_SUFFIX)
               and bool(ctypes.CDLL.__getitem__(self, "ldk_cpu_avx2")()))
        if avx2 is None:
            avx2 = os.environ.get(ENV_VAR, "").strip().lower() != "sse2"
        self.avx2 = bool(avx2 and has)

    def _has(self, name: str) -> bool:
        try:
            ctypes.CDLL.__getitem__(self, name)
            return True
        except AttributeError:
            return False

    def __getitem__(self, name):
        if isinstance(name, str) and getattr(self, "avx2", False) and self._has(name + AVX2_SUFFIX):
            func = ctypes.CDLL.__getitem__(self, name + AVX2_SUFFIX)
            func.__name__ = name
            return func
        return ctypes.CDLL.__getitem__(self, name)


def _cache_dir() -> Path:
    if os.environ.get(CACHE_VAR):
        return Path(os.environ[CACHE_VAR])
    base = os.environ.get("XDG_CACHE_HOME") or (os.path.join(os.path.expanduser("~"), ".cache")
                                                 if os.path.expanduser("~") != "~" else tempfile.gettempdir())
    return Path(base) / "linkdamp"


_LIBRARY: list = []      # [CDLL or None, reason]


def declare(lib):
    """The ctypes declarations of the kernel's functions on lib (a ctypes.CDLL of the kernel); returns lib.
    AttributeError if a function is missing."""
    double_p, c_double = ctypes.c_void_p, ctypes.c_double
    lib.ldk_step.argtypes = [ctypes.POINTER(_Model), double_p, c_double, c_double, c_double, c_double,
                             c_double, c_double, c_double, c_double, c_double, c_double, double_p, double_p]
    lib.ldk_step.restype = ctypes.c_int
    lib.ldk_outputs.argtypes = [ctypes.POINTER(_Model), c_double, double_p, c_double, c_double, c_double,
                                c_double, c_double, c_double, c_double, c_double, double_p]
    lib.ldk_outputs.restype = ctypes.c_int
    lib.ldk_step_mean_torque.argtypes = [ctypes.POINTER(_Model), c_double, c_double, double_p, double_p,
                                         c_double, c_double, c_double, c_double, c_double, c_double, c_double,
                                         c_double, double_p]
    lib.ldk_step_mean_torque.restype = ctypes.c_int
    lib.ldk_advance_block.argtypes = None      # called with prepared c_void_p arguments (advancer)
    lib.ldk_advance_block.restype = ctypes.c_int
    lib.ldk_workspace.argtypes = [ctypes.c_int] * 5
    lib.ldk_workspace.restype = ctypes.c_size_t
    lib.ldk_keep_size.argtypes = [ctypes.c_int] * 3
    lib.ldk_keep_size.restype = ctypes.c_size_t
    return lib


def load_library():
    """The kernel's ctypes.CDLL, or None (the reason logged once on the "linkdamp" logger)."""
    if _LIBRARY:
        return _LIBRARY[0]
    lib, reason = None, ""
    if os.environ.get(ENV_VAR, "").strip().lower() == "python":
        reason = f"{ENV_VAR}=python"
    else:
        try:
            name = library_name()
            path = SOURCE.with_name(name)
            if not path.is_file():
                path = _cache_dir() / name
                if not path.is_file():
                    path = compile_library(path.parent)
            lib = declare(KernelLibrary(path))
        except (OSError, RuntimeError, AttributeError) as exc:
            lib, reason = None, str(exc)
    if lib is None:
        (log.info if reason.startswith(ENV_VAR) else log.warning)(
            f"linkdamp: the compiled reduced-model kernel is not used ({reason}); the reduced four-bar runs "
            f"its Python step (same results, slower)")
    _LIBRARY[:] = [lib, reason]
    return lib


def unsupported(model) -> str | None:
    """Why the kernel cannot run this ReducedFourBarModel (None: it can)."""
    if model._elastic_axial:
        return "axial_force='elastic' (state-dependent geometric stiffness)"
    if type(model.law) not in (ConstantLoss, ParabolicLoss, ExponentialLoss):
        return f"loss-factor law {type(model.law).__name__}"
    if model.reading not in ("amplitude", "instantaneous"):
        return f"reading {model.reading!r}"
    return None


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class ReducedKernel:
    """The C view of a ReducedFourBarModel (its tensors, kept alive here) for ldk_step and ldk_outputs."""

    def __init__(self, model, lib):
        self.lib = lib
        m = self._m = _Model()
        N = model.n_el
        ng = model.rocker.c_unit.shape[1]
        m.r, m.n_el, m.ng = model.n_dof, N, ng
        law = model.law
        if isinstance(law, ConstantLoss):
            m.law = 0
        elif isinstance(law, ParabolicLoss):
            m.law, m.law_c[0], m.law_c[1], m.law_c[2] = 1, law.c2, law.c1, law.c0
        else:
            m.law, m.law_c[0], m.law_c[1] = 2, law.a, law.b
        m.reading = 1 if model.reading == "instantaneous" else 0
        m.stiffness = 1 if model._kinetostatic else 0
        m.harmonics = len(model._harmonics) if m.stiffness else 0
        m.half_h = 0.5 * model.rocker.height
        geo = model.geometry
        m.crank, m.coupler, m.rocker, m.frame = geo.crank, geo.coupler, geo.rocker, geo.frame
        if model._omega_nodes is None:
            m.omega_grid, m.omega_value = 0, float(model.params.omega)
        else:
            m.omega_grid = len(model._omega_nodes)
        keep = {}

        def arr(name, a, dtype=float):
            a = keep[name] = np.ascontiguousarray(a, dtype=dtype)
            setattr(m, name, _ptr(a))

        # M, K_e, C, K_G are symmetric: the tensors keep the upper triangles' columns (tri: their flat
        # indices, then those of the mirrored entries)
        r = model.n_dof
        iu, ju = np.triu_indices(r)
        upper = iu * r + ju
        m.np = upper.size
        m.nc = model.condensed
        arr("tri", np.concatenate((upper, ju * r + iu)), np.intc)

        def packed(T, blocks):
            return T.reshape(T.shape[0], blocks, r * r)[:, :, upper].reshape(T.shape[0], -1)

        arr("T_mkc", packed(model._T_mkc, 3))
        arr("mkc0", packed(model._mkc0[None], 3)[0])
        arr("Tp", model._Tp)
        arr("cw", model._damping_weights)
        arr("SP", model._SP)
        # SP's three blocks (ns x r each) transposed (r x ns): S^T = SP^T_0 + c4 SP^T_1 + s4 SP^T_2 directly
        SP = np.asarray(model._SP, dtype=float)
        arr("SPt", SP.reshape(3, -1, r).transpose(0, 2, 1))
        arr("out_c", model._out[0])
        arr("out_r", model._out[1])
        # the outputs' sums over the feature columns whose coefficients are not all 0 (the rest add exact
        # zeros): out_c (5 rows), out_r (3 rows), out_c's torque rows 3, 4 (outputs_of)
        sets = [np.asarray(t, dtype=float) for t in (model._out[0], model._out[1], model._out[0][3:5])]
        cols = [np.flatnonzero(np.any(t != 0.0, axis=0)) for t in sets]
        m.nz_c, m.nz_r, m.nz_t = (c.size for c in cols)
        arr("z_cols", _feature_terms(np.concatenate(cols), r, m.n_el), np.intc)
        arr("z_out", np.concatenate([t[:, c].ravel() for t, c in zip(sets, cols)]))
        if m.stiffness:
            arr("TG", packed(model._TG, 1))
            # the elements whose rotating parts (ab != 00) of TG are all zero (those away from the joint B)
            arr("g_turns", np.any(model._TG.reshape(-1, 9, r * r)[:, 1:] != 0.0, axis=(1, 2)), np.intc)
            arr("axial_f", model._axial_fourier)
        if m.omega_grid:
            arr("omega_nodes", model._omega_nodes)
        # the angle cache: the crank angle's part of the matrices for the last few angles (shared by this
        # view and the integrators' copies; all NaN: empty)
        arr("keep", np.full(lib.ldk_keep_size(m.r, m.n_el, m.ng), np.nan))
        self._keep = keep
        self._ng = ng
        self._work_size = None
        self._out = np.empty(len(OUTPUT_KEYS))
        self._info = np.empty(3)
        # ldk_advance's state arrays z0, z (their addresses once; shared by the integrators' advancers)
        self._z_in, self._z_out = np.empty(2 * r), np.empty(2 * r)

    def _workspace(self, m: _Model, kc: int) -> np.ndarray:
        size = self.lib.ldk_workspace(m.r, m.n_el, m.ng, m.harmonics, kc)
        return np.zeros(size)

    def for_integrator(self, iteration: str, tol: float, max_passes: int, coef: np.ndarray, scale: np.ndarray,
                       reuse_tol: float = 0.0, keys: np.ndarray | None = None):
        """A copy of the model's view with an integrator's settings and its own workspace: (struct, keep).
        reuse_tol, keys: ReducedIntegrator's exponential_reuse and its key store (written by the kernel: kept
        alive by the integrator; None with reuse_tol 0)."""
        m = _Model.from_buffer_copy(self._m)
        m.iteration = 1 if iteration == "forcing" else 0
        m.tol, m.max_passes = float(tol), int(max_passes)
        m.reuse_tol = float(reuse_tol) if keys is not None else 0.0
        m.expo_keys = _ptr(keys) if keys is not None else None
        coef = np.ascontiguousarray(coef, dtype=float)
        scale = np.ascontiguousarray(scale, dtype=float)
        m.kc = coef.shape[1]
        work = self._workspace(m, m.kc)
        m.coef, m.scale, m.work = _ptr(coef), _ptr(scale), _ptr(work)
        return m, (coef, scale, work)

    def advancer(self, m: _Model):
        """ldk_advance for the integrator's view m (for_integrator) as a function advance(z0, t0, dt, motion,
        t_out, mean=True): the step of ``step`` with its step-mean crank torque (mean False: not computed, None
        returned for it; a caller that needs it later gets the same number from advance.mean_torque) and, at the
        last internal step (t_out [s]: the time of the outputs; None: not), the outputs
        there: (status, z, passes, change, exponentials, mean torque [N m] or None, extra or None), extra = a
        list of 13 floats: the 11 outputs (OUTPUT_KEYS), the rocker's strain amplitude of the state at t_out
        ("instantaneous") and |q| of z. None where the part failed (the caller computes it in Python). z0:
        float64 of shape (2 r,); t0, dt, t_out and the motion's fields: floats; the motion a CrankMotion or a
        PolynomialCrankMotion (_jerks).

        One foreign call per step (ldk_advance_block): the scalars packed into one block, the results in one
        array read by one tolist, the pointers prepared once (ctypes converts no argument per call).

        advance.mean_torque(z0, z1, t0, dt, motion): the step-mean crank torque [N m] of the step from z0 to z1
        (ldk_step_mean_torque, through the same block; its geometries through the angle cache: the numbers
        advance computes with the step), None where it failed (the caller computes it in Python).

        advance.lean_step(z0, t0, dt, m_t0, theta0, omega0, alpha, t_out, mean, limit): advance(z0, t0, dt,
        CrankMotion(m_t0, theta0, omega0, alpha), t_out, mean) for ElasticLinkage.do_step's lean path, with its
        check of the outputs in the same call (ldk_advance_block): (z, v), v = the results' list [info (5),
        out (14), check], check 1.0 where the step converged with its outputs, its six strains within ±limit
        and every output finite, z (a new array) only then, else None. z0 the array the last call of these
        functions (of any integrator of the model: they share the state buffers) returned: not copied, its
        values are in the buffer already."""
        z_in, z_out = self._z_in, self._z_out
        args = (ctypes.c_double * 15)()
        res = np.empty(5 + 3 + len(OUTPUT_KEYS) + 1)
        pointers = tuple(ctypes.c_void_p(a) for a in (ctypes.addressof(m), ctypes.addressof(args), _ptr(z_in),
                                                      _ptr(z_out), _ptr(res)))
        call, pack = prepared_call(self.lib.ldk_advance_block, pointers), struct.Struct("8d").pack_into
        pack_jerks, linear, pack_lean = struct.Struct("4d").pack_into, CrankMotion, struct.Struct("15d").pack_into
        jerky = [False]    # args[8:12] hold a PolynomialCrankMotion's (jerk, jerk_rate, crackle, pop); else zeros
        means = [True]     # True: args[12] is 0.0 (the mean torque computed); False: 1.0; None: 2.0 (mean_torque)
        leaning = [False]  # args[13] is not 0.0 (lean_step's)
        # [the array whose values z_out holds (returned by the last call), or None], shared by the model's advancers
        last = self.__dict__.setdefault("_z_last", [None])

        def pack_motion(t0, dt, motion, t_out):
            """args[0:12]: the step, the outputs' time (t_out None: no outputs) and the crank motion."""
            if t_out is None:
                pack(args, 0, t0, dt, 0.0, 0.0, motion.t0, motion.theta0, motion.omega0, motion.alpha)
            else:
                pack(args, 0, t0, dt, 1.0, t_out, motion.t0, motion.theta0, motion.omega0, motion.alpha)
            if type(motion) is not linear:
                pack_jerks(args, 64, motion.jerk, motion.jerk_rate, motion.crackle, motion.pop)
                jerky[0] = True
            elif jerky[0]:   # a CrankMotion after a polynomial one: its jerks are 0
                pack_jerks(args, 64, 0.0, 0.0, 0.0, 0.0)
                jerky[0] = False

        def advance(z0, t0, dt, motion, t_out, mean=True):
            z_in[:] = z0          # into buffers of known addresses (an ndarray's .ctypes costs more than the copy;
            #                       the slice assignment less than np.copyto's dispatch)
            if leaning[0]:
                args[13] = 0.0
                leaning[0] = False
            pack_motion(t0, dt, motion, t_out)
            if mean is not means[0]:
                args[12] = 0.0 if mean else 1.0
                means[0] = mean
            status = call()
            v = res.tolist()    # info (5), out (14), check
            extra = v[6:19] if (t_out is not None and v[4]) else None
            z = last[0] = z_out.copy()
            return status, z, int(v[0]), v[1], int(v[2]), (v[5] if v[3] else None), extra

        def lean_step(z0, t0, dt, m_t0, theta0, omega0, alpha, t_out, mean, limit):
            if z0 is last[0]:
                chained = 2.0
            else:
                z_in[:] = z0
                chained = 1.0
            # the whole block at once (a CrankMotion: no jerks)
            pack_lean(args, 0, t0, dt, 1.0, t_out, m_t0, theta0, omega0, alpha, 0.0, 0.0, 0.0, 0.0,
                      0.0 if mean else 1.0, chained, limit)
            jerky[0], means[0], leaning[0] = False, bool(mean), True
            call()
            v = res.tolist()
            if v[19]:
                z = last[0] = z_out.copy()
                return z, v
            last[0] = None
            return None, v

        def mean_torque(z0, z1, t0, dt, motion):
            z_in[:] = z0
            z_out[:] = z1
            last[0] = z1      # its values (never changed in place)
            pack_motion(t0, dt, motion, None)
            args[12] = 2.0
            means[0] = None
            return float(res[5]) if call() == STATUS_OK else None

        advance.mean_torque, advance.lean_step = mean_torque, lean_step
        # lean_step's parts for the FMU's binary, which makes the same call itself (build/export/pyfmi2_bridge.c,
        # linkage_lean_step): ldk_advance_block's address and its pointers, last, z_out's copy and the block's flags
        advance.c_step = (ctypes.cast(self.lib.ldk_advance_block, ctypes.c_void_p).value,
                          *(p.value for p in pointers), last, z_out.copy, jerky, means, leaning)
        return advance

    def step(self, m: _Model, z0: np.ndarray, t0: float, dt: float, motion):
        """(status, z, passes, change, exponentials) of ldk_step; status STATUS_OK, STATUS_NOT_CONVERGED or a
        failure (> 1: re-take the step in Python)."""
        z = np.empty(z0.size)
        info = self._info
        status = self.lib.ldk_step(ctypes.byref(m), z0.ctypes.data, t0, dt, motion.t0, motion.theta0, motion.omega0,
                                   motion.alpha, *_jerks(motion), z.ctypes.data, info.ctypes.data)
        return status, z, int(info[0]), float(info[1]), int(info[2])

    def outputs(self, t: float, z: np.ndarray, motion):
        """The 11 outputs (OUTPUT_KEYS), shape (11,); None on failure (the caller computes them in Python)."""
        if self._work_size is None:
            self._m.kc = 1
            self._work = self._workspace(self._m, 1)
            self._m.work = _ptr(self._work)
            self._work_size = self._work.size
        out = self._out
        status = self.lib.ldk_outputs(ctypes.byref(self._m), t, z.ctypes.data, motion.t0, motion.theta0,
                                      motion.omega0, motion.alpha, *_jerks(motion), out.ctypes.data)
        return out if status == STATUS_OK else None

    def step_mean_torque(self, t0: float, dt: float, z0: np.ndarray, z1: np.ndarray, motion):
        """linkdamp.fourbar.outputs.step_mean_crank_torque compiled [N m]; None on failure (the caller computes
        it in Python). z0, z1: contiguous float64 of shape (2 r,)."""
        if self._work_size is None:
            self.outputs(t0, z0, motion)          # allocates the outputs' workspace
        out = self._out
        status = self.lib.ldk_step_mean_torque(ctypes.byref(self._m), t0, dt, z0.ctypes.data, z1.ctypes.data,
                                               motion.t0, motion.theta0, motion.omega0, motion.alpha,
                                               *_jerks(motion), out.ctypes.data)
        return float(out[0]) if status == STATUS_OK else None


def _feature_terms(cols: np.ndarray, r: int, n_el: int) -> np.ndarray:
    """outputs_of's term of each feature column j of the outputs (the features 3 r (3 + N) + 4 of
    _reduced_kernel.c: a q, the N elements' axial forces times a q, a qdd, a qd / omega, kk), decoded once:
    shape (len(cols), 4), (kind 0 to 4 in that order, index into a, into q / qdd / qd / kk, into the axial
    forces), the C division and remainder of the columns by r and 3 r."""
    b0 = 3 * r
    b1 = b0 + n_el * b0
    terms = []
    for j in map(int, cols):
        if j < b0:
            terms.append((0, j // r, j % r, 0))
        elif j < b1:
            i = (j - b0) % b0
            terms.append((1, i // r, i % r, (j - b0) // b0))
        elif j < b1 + 2 * b0:
            kind, i = divmod(j - b1, b0)
            terms.append((2 + kind, i // r, i % r, 0))
        else:
            terms.append((4, 0, j - b1 - 2 * b0, 0))
    return np.array(terms, dtype=np.intc).reshape(-1, 4)


def _jerks(motion) -> tuple[float, float, float, float]:
    """(jerk, jerk_rate, crackle, pop) of a crank motion for the kernel's motion[4:8]: a CrankMotion's zeros, a
    PolynomialCrankMotion's own (linkdamp.kinematics; the kernel's crank_at is its ``state``)."""
    if type(motion) is CrankMotion:
        return 0.0, 0.0, 0.0, 0.0
    return motion.jerk, motion.jerk_rate, motion.crackle, motion.pop


def kernel_for(model, choice):
    """ReducedKernel of the model, or None: choice None (use it when available and supported), True (required:
    RuntimeError otherwise), False (never)."""
    if choice is False:
        return None
    why = unsupported(model)
    lib = load_library() if why is None else None
    if lib is None:
        if choice is True:
            raise RuntimeError(f"the compiled reduced-model kernel is not available: "
                               f"{why or _LIBRARY[1]}")
        if why is not None:
            log.info(f"linkdamp: the compiled reduced-model kernel does not cover {why}: Python step")
        return None
    return ReducedKernel(model, lib)


def prepared_call(function, pointers: tuple):
    """function(*pointers) as a callable of no arguments, for a ctypes function of the library returning an int
    called with the same pointers (ctypes.c_void_p) at every call: under the FMU's binary its call_pointers,
    which converts nothing per call (build/export/pyfmi2_bridge.c; the same C call), else the ctypes call."""
    direct = getattr(sys.modules.get("_linkdamp_fmu_import_1"), "call_pointers", None)
    if direct is None:
        return functools.partial(function, *pointers)
    return functools.partial(direct, ctypes.cast(function, ctypes.c_void_p).value, *(p.value or 0 for p in pointers))
