"""The compiled step kernel (``_kernel.c``): build, load, bind.

A time step of the condensed system is ~80 numpy calls on arrays of a few
dozen numbers; their fixed cost, not the arithmetic, is what a step costs.
``_kernel.c`` does the same arithmetic in one call.  It needs only a C compiler
at install time (``make`` runs ``python -m vbi_core.ckernel``) and is loaded
with ctypes; without it the stepper runs the numpy path, which stays the
reference (a test compares the two).  ``VBI_KERNEL=numpy`` forces the numpy path.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from functools import partial
from pathlib import Path

import numpy as np

from .derived import per_object_for_life
from .step_state import FIELDS, RECORDED

_HERE = Path(__file__).resolve().parent
_SOURCE = _HERE / "_kernel.c"
_CPU_SOURCE = _HERE / "_cpu.c"


# Nothing built here may hold instructions a CPU that loads it lacks (an FMU, a
# venv on a shared disk): the kernel is compiled for the platform's baseline and
# for faster instruction-set levels, and load() picks the best one this CPU runs,
# asked of the CPU itself (cpuid, through the baseline-compiled helper _cpu.c).
_FLAGS = ["-O3", "-fPIC", "-shared", "-std=c99", "-fopenmp-simd", "-funroll-loops"]


def _arch_flags() -> list[tuple[str, int, list[str]]]:
    """The variants of this platform, ``(name, level, flags)``, baseline first;
    ``level`` is what ``vbi_cpu_level()`` (``_cpu.c``) must answer at least."""
    machine = platform.machine().lower()
    if machine in ("x86_64", "amd64"):
        return [("x86-64", 0, ["-march=x86-64", "-mtune=generic"]),
                # -std=c99 alone keeps a·b + c as two roundings; where the CPU has FMA the products of a
                # step are fused multiply-adds (0.91x the time of a step, measured); the baseline keeps
                # two roundings, so its numbers are the same on every x86-64 CPU
                ("x86-64-v3", 3, ["-march=x86-64-v3", "-mtune=haswell", "-ffp-contract=fast"]),  # AVX2 + FMA
                ("x86-64-v4", 4, ["-march=x86-64-v4", "-mtune=skylake-avx512", "-ffp-contract=fast"])]  # + AVX-512
    if machine in ("aarch64", "arm64"):
        return [("aarch64", 0, ["-march=armv8-a"])]
    return [("generic", 0, [])]


def _baseline_flags() -> list[str]:
    return _arch_flags()[0][2]


def cache_dir() -> Path:
    """Where the libraries are built: ``$VBI_CACHE_DIR``, else ``$XDG_CACHE_HOME/vbi``
    (``~/.cache/vbi``), sub-folder ``kernel``; created 0755, owned by the user."""
    base = os.environ.get("VBI_CACHE_DIR")
    if not base:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "vbi"
    return Path(base) / "kernel"


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else str(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:12]


def library_name(variant: str) -> str:
    """File name of the kernel library of ``variant`` (one of ``_arch_flags()``):
    it hashes the source and every flag, so a changed source or flag never loads an old library."""
    flags = next(f for name, _, f in _arch_flags() if name == variant)
    return f"_kernel_{variant}_{_digest(_SOURCE.read_bytes(), *_FLAGS, *flags)}.so"


def _cpu_name() -> str:
    return f"_cpu_{_digest(_CPU_SOURCE.read_bytes(), *_FLAGS, *_baseline_flags())}.so"


def _trusted(path: Path) -> bool:
    """A file (or folder) this user may load from: owned by the user (or root) and
    writable by nobody else, so another account cannot plant code in it."""
    try:
        st = path.stat()
    except OSError:
        return False
    return st.st_uid in (os.geteuid(), 0) and not st.st_mode & 0o022


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")


def _ensure_cache() -> Path:
    d = cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    if d.stat().st_uid == os.geteuid():
        os.chmod(d, 0o755)
    if not _trusted(d):
        raise OSError(f"{d} is not owned by this user or is writable by others; set VBI_CACHE_DIR")
    return d


def compile_library(cc: str, source: Path, target: Path, extra: list[str] = ()) -> None:
    """Compile a C file of this project into a shared library for the platform's
    baseline (``fmu/build.py`` builds the FMU's guard with it)."""
    _compile(cc, source, _baseline_flags(), target, list(extra))


def _compile(cc: str, source: Path, flags: list[str], target: Path, libs: list[str] = ()) -> None:
    """Compile ``source`` into ``target`` (mode 0755) through a private temporary
    file in the same folder, moved into place when complete."""
    fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=target.parent)
    os.close(fd)
    try:
        # the simd pragmas let the dot products vectorise without -ffast-math
        subprocess.run([cc, *_FLAGS, *flags, "-o", tmp, str(source), "-lm", *libs], check=True,
                       capture_output=True, text=True)
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


def build_all(dest: Path | None = None, verbose: bool = True) -> dict[str, Path]:
    """Compile the CPU helper and every variant of this platform into ``dest``
    (default: :func:`cache_dir`); returns ``{name: path}`` of what exists there
    (the helper as ``"cpu"``), empty when no C compiler works (the numpy path is
    then used).  A faster variant that this compiler cannot build is left out."""
    cc = _compiler()
    if cc is None:
        if verbose:
            print("vbi: no C compiler found; the solver will use its (slower) numpy path", file=sys.stderr)
        return {}
    try:
        d = _ensure_cache() if dest is None else Path(dest)
    except OSError as exc:
        if verbose:
            print(f"vbi: cannot use the kernel cache ({exc}); the solver will use its numpy path", file=sys.stderr)
        return {}
    out: dict[str, Path] = {}
    jobs = [("cpu", _CPU_SOURCE, _baseline_flags(), d / _cpu_name())]
    jobs += [(name, _SOURCE, flags, d / library_name(name)) for name, _, flags in _arch_flags()]
    for k, (name, source, flags, target) in enumerate(jobs):
        if not target.exists():
            try:
                _compile(cc, source, flags, target)
            except (subprocess.CalledProcessError, OSError) as exc:  # OSError: no such compiler
                if verbose:
                    what = "the step kernel" if k <= 1 else f"the {name} variant of the step kernel"
                    print(f"vbi: compiling {what} failed ({' '.join(flags)}):\n{getattr(exc, 'stderr', exc)}",
                          file=sys.stderr)
                if k <= 1:  # the helper and the baseline are needed
                    return {}
                continue
        out[name] = target
    return out


def build(verbose: bool = True) -> Path | None:
    """Compile the kernel (every variant of this platform) into the user's cache;
    returns the path of the library this CPU loads, or None when no C compiler is
    available (the numpy path is then used)."""
    if not build_all(verbose=verbose):
        return None
    return _library_path()


_CPU_LEVEL: int | None = None


def cpu_level() -> int:
    """The instruction-set level of this CPU (``_cpu.c``): 0 baseline, 3 x86-64-v3,
    4 x86-64-v4; 0 when the helper is not built."""
    global _CPU_LEVEL
    if _CPU_LEVEL is None:
        _CPU_LEVEL = 0
        for folder in (_HERE, cache_dir()):
            path = folder / _cpu_name()
            if path.exists() and (folder == _HERE or _trusted(path)):
                try:
                    fn = ctypes.CDLL(str(path)).vbi_cpu_level
                    fn.restype = ctypes.c_int
                    fn.argtypes = []
                    _CPU_LEVEL = int(fn())
                    break
                except (OSError, AttributeError):
                    continue
    return _CPU_LEVEL


def selected_variant() -> str:
    """The variant this CPU runs: the fastest of :func:`_arch_flags` its level allows;
    ``VBI_KERNEL_VARIANT=<name>`` asks for a slower one (the baseline's numbers on any
    CPU, benchmarks); one the CPU cannot run is not taken."""
    variants = _arch_flags()
    level = cpu_level()
    wanted = os.environ.get("VBI_KERNEL_VARIANT")
    for name, need, _ in variants:
        if name == wanted and need <= level:
            return name
    return [name for name, need, _ in variants if need <= level][-1]


def _library_path() -> Path:
    """The library this CPU loads: bundled beside the source (an FMU carries every
    variant there), else in the user's cache."""
    name = library_name(selected_variant())
    bundled = _HERE / name
    return bundled if bundled.exists() else cache_dir() / name


_DP = ctypes.POINTER(ctypes.c_double)
_LP = ctypes.POINTER(ctypes.c_long)


class _Ctx(ctypes.Structure):
    _fields_ = [
        ("nc", ctypes.c_long), ("nw", ctypes.c_long), ("nf", ctypes.c_long), ("ni", ctypes.c_long),
        ("nb", ctypes.c_long), ("nin", ctypes.c_long),
        ("offsets", _DP),
        ("mode_base", _DP), ("mode_scale", ctypes.c_double), ("mode_offset", ctypes.c_double),
        ("mode_n", ctypes.c_long),
        ("track_base", _DP), ("track_scale", ctypes.c_double), ("track_offset", ctypes.c_double),
        ("track_n", ctypes.c_long),
        ("mode_d1_base", _DP), ("mode_d2_base", _DP),
        ("w_matrix", _DP), ("w_const", _DP), ("g_fi", _DP), ("d_ii", _DP), ("bridge_diag", _DP),
        ("bridge_history", _DP), ("nm_update", _DP), ("nm_gain", _DP),
        ("w_stride", ctypes.c_long), ("wc_stride", ctypes.c_long), ("g_stride", ctypes.c_long), ("d_stride", ctypes.c_long),
        ("mask", _DP), ("rem_base", _DP), ("rem_diff", _DP), ("rem_y0", ctypes.c_double),
        ("rem_inv_dy", ctypes.c_double), ("rem_n", ctypes.c_long), ("rem_coef", _DP), ("speed_coef", _DP),
        ("static_load", _DP), ("roll1", ctypes.c_double), ("y_limit", ctypes.c_double),
        ("state", _DP), ("state_new", _DP), ("z", _DP), ("phi", _DP), ("track", _DP), ("phi_state", _DP),
        ("w", _DP), ("out", _DP), ("u", _DP), ("r", _DP), ("ci", _DP), ("s_inv", _DP), ("piv", _LP),
        ("hb", _DP), ("qb", _DP), ("dq", _DP), ("rhs", _DP), ("qnew", _DP), ("tmp", _DP),
        ("err_index", ctypes.c_long), ("err_value", ctypes.c_double),
        ("rec_state", _DP), ("rec_u", _DP), ("rec_r", _DP), ("rec_ci", _DP),
        ("rec_time", _DP), ("rec_position", _DP), ("rec_speed", _DP),
        ("peaks", _DP), ("n_stations", ctypes.c_long), ("station_vertical", _DP), ("station_lateral", _DP),
        ("carbody_slot", _LP), ("wheel_p0", _DP), ("ws_valid", _DP), ("f11", _DP), ("f12", _DP),
        ("geo_base", _DP), ("geo_diff", _DP), ("geo_inv_dy", ctypes.c_double), ("geo_offset", ctypes.c_double),
        ("geo_tmax", ctypes.c_double), ("geo_n", ctypes.c_long),
        ("half_gauge", ctypes.c_double), ("r0", ctypes.c_double), ("h1", ctypes.c_double), ("g1", ctypes.c_double),
        ("on_bridge", _LP),
        ("cp_ptr", _LP), ("cp_col", _LP), ("cp_val", _DP), ("cp_stride", ctypes.c_long),
        ("t_solve", _DP), ("t_stride", ctypes.c_long),
        ("rec_index", _LP), ("rec_n", ctypes.c_long),
        ("mode_support", _LP),
    ]


def _declare_time_loop(lib) -> None:
    """Argument types of the time loop's entry points (declared on first binding)."""
    if getattr(lib, "_vbi_time_loop_declared", False):
        return
    ctx = ctypes.POINTER(_Ctx)
    # vbi_advance(ctx, n, dt, speeds, ext_track, refresh_steps, speed_ref, has_contact, divergence_limit,
    #             speed_floor, every, phase, row0, row_cap, scal, counts)
    lib.vbi_advance.argtypes = [ctx, ctypes.c_long, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long,
                                ctypes.c_double, ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_long,
                                ctypes.c_long, ctypes.c_long, ctypes.c_long, _DP, _LP]
    lib.vbi_advance.restype = ctypes.c_int
    # vbi_peaks(ctx, speed, has_contact, speed_floor)
    lib.vbi_peaks.argtypes = [ctx, ctypes.c_double, ctypes.c_int, ctypes.c_double]
    lib.vbi_peaks.restype = None
    lib._vbi_time_loop_declared = True


_LIB = None
_LIB_TRIED = False


def load():
    """The loaded library, or None (not built, or ``VBI_KERNEL=numpy``)."""
    global _LIB, _LIB_TRIED, _CPU_LEVEL
    if os.environ.get("VBI_KERNEL", "").lower() == "numpy":
        return None
    if not _LIB_TRIED:
        _LIB_TRIED = True
        path = _library_path()
        if not path.exists() and path.parent != _HERE:
            # the source changed since the last build (a pull, an edit) or nothing was built yet:
            # compile now rather than run the numpy path, 5-8x slower, without a word
            build_all(verbose=False)
            _CPU_LEVEL = None  # asked before the CPU helper existed: ask again
            path = _library_path()
            if not path.exists():
                print("vbi: the compiled step kernel is not available (no working C compiler?); the solver "
                      "runs its numpy path, 5-8x slower (python -m vbi_core.ckernel says why)", file=sys.stderr)
        # bundled beside the source (an FMU): as trusted as the source; the cache: checked
        if path.exists() and (path.parent == _HERE or (_trusted(path) and _trusted(path.parent))):
            try:
                lib = ctypes.CDLL(str(path))
                lib.vbi_kinematics.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_int]
                lib.vbi_kinematics.restype = None
                lib.vbi_refresh.argtypes = [ctypes.POINTER(_Ctx)]
                lib.vbi_refresh.restype = ctypes.c_long
                # vbi_solve(ctx, speed, speed_ref, has_contact, divergence_limit, speed_floor)
                lib.vbi_solve.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_double, ctypes.c_double, ctypes.c_int,
                                          ctypes.c_double, ctypes.c_double]
                lib.vbi_solve.restype = ctypes.c_int
                # vbi_step(ctx, position, speed, accel, external_track, refresh, speed_ref, has_contact,
                #          divergence_limit, speed_floor)
                lib.vbi_step.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                         ctypes.c_int, ctypes.c_int, ctypes.c_double, ctypes.c_int,
                                         ctypes.c_double, ctypes.c_double]
                lib.vbi_step.restype = ctypes.c_int
                lib.vbi_capture.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_long]
                lib.vbi_capture.restype = None
                _LIB = lib
            except OSError:
                _LIB = None
    return _LIB


def _ptr(a: np.ndarray):
    assert a.flags.c_contiguous, "kernel arrays must be C-contiguous"
    if a.dtype == np.float64:
        return a.ctypes.data_as(_DP)
    return a.ctypes.data_as(_LP)


class KernelBinding:
    """Pointers to the stepper's arrays, in the layout ``_kernel.c`` expects.
    Holds a reference to every array it points to."""

    def __init__(self, lib, stepper):
        _declare_time_loop(lib)
        self.lib = lib
        st = stepper
        lay = st.layout
        self.keep: dict[str, np.ndarray] = {}
        c = _Ctx()
        d = st.dims
        c.nc, c.nw, c.nf, c.ni, c.nb, c.nin = d.n_cars, d.n_wheelsets, d.n_free, d.n_interface, d.n_modes, d.n_in
        self.ctx = c
        self._set("offsets", np.ascontiguousarray(lay.wheelset_offsets_m, dtype=float))
        m = st.modes
        self._set("mode_base", m.base.reshape(m.base.shape[0], -1))
        c.mode_scale, c.mode_offset, c.mode_n = m._scale, m._offset, m.n
        for name, table in (("mode_d1", st.mode_d1), ("mode_d2", st.mode_d2)):
            self._set(f"{name}_base", table.base.reshape(table.base.shape[0], -1))
        if st.track_table is not None:
            t = st.track_table
            self._set("track_base", t.base)
            c.track_scale, c.track_offset, c.track_n = t._scale, t._offset, t.n
        n_c, n_w, n_i = lay.n_cars, lay.n_wheelsets, lay.n_interface
        zero_cw = np.zeros(n_c * n_w)
        ct = st.contact
        if ct is not None:
            lin = ct.linearised
            self._set("mask", ct.mask.astype(float).ravel())
            self._set("rem_base", lin.base)
            self._set("rem_diff", lin.diff)
            c.rem_y0, c.rem_inv_dy, c.rem_n = lin.y0_m, lin.inv_dy, lin.n
            self._set("rem_coef", np.ascontiguousarray(ct.remainder_coef.reshape(-1, 6)))
            self._set("speed_coef", np.ascontiguousarray(ct.speed_coef.reshape(-1, 4)))
            self._set("static_load", np.ascontiguousarray(ct.params.static_load_N))
            c.roll1, c.y_limit = lin.roll1, lin.y_limit_m
        else:
            for name in ("mask", "static_load"):
                self._set(name, zero_cw)
        n_b = st.dims.n_modes
        n_tot = st.dims.n_state
        for f in FIELDS:  # the step buffers, bound by their one description
            self._set(f.name, getattr(st.buffers, f.name))
        self._set("state_new", np.zeros_like(st.buffers.state))
        self._set("phi_state", np.zeros((n_c * n_i, 3)))
        self._set("out", np.zeros((n_c, lay.n_free + n_i)))
        for name, size in (("hb", n_b), ("qb", n_b), ("dq", n_b), ("rhs", n_b), ("qnew", n_tot),
                           ("tmp", max(n_c * n_i * n_b, n_c * n_i, 6 * n_b, 1))):
            self._set(name, np.zeros(size))
        self._set("on_bridge", np.ones(n_c * lay.n_wheelsets, dtype=self.keep["piv"].dtype))
        self._set("mode_support", np.ascontiguousarray(st.mode_support, dtype=self.keep["piv"].dtype))
        self._bind_peak_inputs(st)
        self.bind_condensed(st.current_system)

    def _bind_peak_inputs(self, st) -> None:
        """What the time loop needs to form the summary's responses at every step."""
        c, lay = self.ctx, st.layout
        stations = st.station_shapes()
        c.n_stations = st.dims.n_stations
        self._set("station_vertical", np.ascontiguousarray(stations[0], dtype=float))
        self._set("station_lateral", np.ascontiguousarray(stations[1], dtype=float))
        self._set("carbody_slot", np.ascontiguousarray(st.carbody_slots[:, :2], dtype=self.keep["piv"].dtype))
        self._set("wheel_p0", np.ascontiguousarray(st.wheel_layout().static_wheel_load_N, dtype=float).ravel())
        self._set("ws_valid", lay.wheelset_valid.astype(float).ravel())
        c.half_gauge, c.r0 = st.half_gauge_m, st.r0_m
        ct = st.contact
        n_cw = lay.n_cars * lay.n_wheelsets
        if ct is None:
            self._set("f11", np.zeros(n_cw))
            self._set("f12", np.zeros(n_cw))
            return
        self._set("f11", np.ascontiguousarray(ct.params.f11_N, dtype=float).ravel())
        self._set("f12", np.ascontiguousarray(ct.params.f12_N_m, dtype=float).ravel())
        base, diff, inv_dy, offset, tmax = ct.table.interpolation_arrays()
        self._set("geo_base", np.ascontiguousarray(base, dtype=float))
        self._set("geo_diff", np.ascontiguousarray(diff, dtype=float))
        c.geo_inv_dy, c.geo_offset, c.geo_tmax, c.geo_n = inv_dy, offset, tmax, base.shape[1]
        c.h1, c.g1 = ct.linearised.h1, ct.linearised.g1

    def bind_recorder(self, rows) -> None:
        """Point the kernel's capture at a recorder block: ``rows.<name>`` for every
        recorded field (leading axis the block's rows) becomes ``rec_<name>``; a field the
        rows do not capture (None: the wheel group) becomes NULL, which the capture skips."""
        for f in RECORDED:
            arr = getattr(rows, f.name)
            if arr is None:
                self.keep.pop(f"rec_{f.name}", None)
                setattr(self.ctx, f"rec_{f.name}", None)
            else:
                self._set(f"rec_{f.name}", arr)
        for name, arr in (("rec_time", rows.t), ("rec_position", rows.pos), ("rec_speed", rows.v)):
            self._set(name, arr)
        self._set("rec_index", np.ascontiguousarray(rows.columns, dtype=self.keep["piv"].dtype))
        self.ctx.rec_n = len(rows.columns)

    def _set(self, name: str, arr: np.ndarray) -> None:
        self.keep[name] = arr
        setattr(self.ctx, name, _ptr(arr))

    def bind_condensed(self, sys_) -> None:
        c = self.ctx
        for name, stride in (("w_matrix", "w_stride"), ("w_const", "wc_stride"), ("g_fi", "g_stride"), ("d_ii", "d_stride")):
            arr = np.ascontiguousarray(getattr(sys_, name))
            shared = bool(np.all(arr == arr[:1]))
            # identical cars share one matrix: the kernel then reads car 0's for all
            self._set(name, arr)
            setattr(c, stride, 0 if shared else int(np.prod(arr.shape[1:])))
        self._set("bridge_diag", np.ascontiguousarray(sys_.bridge_diag))
        self._set("bridge_history", np.ascontiguousarray(sys_.bridge_history))
        self._set("nm_update", np.ascontiguousarray(sys_.newmark_update))
        self._set("nm_gain", np.ascontiguousarray(sys_.newmark_gain))
        self._bind_factors(sys_)
        self.bound = sys_

    def _bind_factors(self, sys_) -> None:
        """W's factors for the kernel's car products (W w = T (B w) with B's nonzero entries only), or
        none (the kernel then multiplies by W).  Built once per condensed system and kept as long as it
        lives, so that the samples of a lockstep batch point at the same arrays (the kernel shares a batch's
        products only where they do)."""
        c = self.ctx
        if sys_.rhs_matrix is None:
            c.cp_val = None
            return
        f = per_object_for_life("car product factors", sys_, partial(_car_product_factors, long_dtype=self.keep["piv"].dtype))
        for name in ("cp_ptr", "cp_col", "cp_val", "t_solve"):
            self._set(name, f[name])
        c.cp_stride, c.t_stride = int(f["cp_stride"]), int(f["t_stride"])


def _car_product_factors(sys_, long_dtype) -> dict:
    """B's nonzero entries row by row (CSR: row pointers into columns and values), and T; one car's
    when every car has the same (stride 0)."""
    b = np.ascontiguousarray(sys_.rhs_matrix, dtype=float)
    t = np.ascontiguousarray(sys_.rhs_solve, dtype=float)
    shared = bool(np.all(b == b[:1]) and np.all(t == t[:1]))
    n_rows = b.shape[1]
    ptr, col, val = [], [], []
    for bc in b[:1] if shared else b:
        rows, cols = np.nonzero(bc)  # row-major: each output row's entries together, in column order
        ptr.append(sum(len(v) for v in val) + np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=n_rows))]))
        col.append(cols)
        val.append(bc[rows, cols])
    return {"cp_ptr": np.ascontiguousarray(np.concatenate(ptr), dtype=long_dtype),
            "cp_col": np.ascontiguousarray(np.concatenate(col + [np.zeros(1, int)]), dtype=long_dtype),
            "cp_val": np.concatenate(val + [np.zeros(1)]),
            "t_solve": np.ascontiguousarray(t[:1] if shared else t),
            "cp_stride": 0 if shared else n_rows + 1, "t_stride": 0 if shared else int(np.prod(t.shape[1:]))}

if __name__ == "__main__":
    path = build()
    print(f"vbi step kernel: {path if path else 'not built (numpy path)'}")
