"""The SSA kernel as a plain C function, cached as object code and loaded without numba.

A simulation process used to spend about 0.6 s CPU before its first event
on numba alone: its import (0.3 s), then its CPU target's set-up when the
cached kernel was loaded (0.3 s, scipy.linalg included). Here numba compiles
:func:`.kernel.run_replicas` once, behind a C entry point (``numba.cfunc``),
and the object code of that one function is kept on disk. A later process
loads it with llvmlite's in-memory linker (the library numba itself uses),
about 60 ms, and calls it through ctypes, which releases the GIL, so the
replicas can be shared among threads.

The cache file is named by a SHA-256 over everything the object code follows
from: the source of the modules compiled into it (:data:`.kernel.SOURCES`
and this file), the numba and llvmlite versions, and the host CPU's name and
features (the code is compiled for this CPU). An edit to the rate function,
the kernel or the draws gives another name, so a stale kernel is never
loaded; it is simply not found, and the new one is built (a few seconds,
once). Files are written whole and renamed into place, so two processes
building at once never see half a file.

The build checks what the object code needs from outside: only ``log``,
``exp`` and the ``mem*`` functions of the C library (no numba runtime, no
Python API: the kernel allocates nothing and raises nothing). Anything else
is an error naming the symbol, never a kernel that crashes later.

Where: ``$FLOTILLA_KERNEL_CACHE`` if set, else the ``__pycache__`` directory
beside this file (as numba's own cache), else ``~/.cache/flotilla`` when the
package directory is read-only.
"""

import ctypes
import hashlib
import importlib.util
import os
import tempfile
import threading
from pathlib import Path

from ..errors import FlotillaError

_PACKAGE = Path(__file__).resolve().parent.parent           # ground_station/
_OWN_SOURCES = ("model/rates.py", "sim/prng.py", "sim/kernel.py", "sim/native.py")
_ALLOWED_EXTERNALS = {"log", "exp", "memset", "memcpy", "memmove"}
_ENTRY = "flotilla_ssa_run_replicas"


class KernelBuildError(FlotillaError):
    """The native kernel could not be built or loaded."""


def _c_args():
    i64, f64, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    # R, M, E, P, stride, table length, then the arrays of run_replicas (after/horizon as doubles)
    return ([i64] * 6 + [ptr] * 8 + [f64, f64] + [ptr] * 11 + [ptr, ptr])


def _numba_version():
    """numba's installed version, read without importing numba (0.3 s) or importlib.metadata (50 ms)."""
    spec = importlib.util.find_spec("numba")
    site = Path(spec.origin).parent.parent
    found = sorted(p.name for p in site.glob("numba-*.dist-info"))
    if len(found) == 1:
        return found[0][len("numba-"):-len(".dist-info")]
    from importlib import metadata  # not a plain site-packages install: ask the slow way

    return metadata.version("numba")


def _key():
    """SHA-256 (hex) naming the object code of this source, toolchain and CPU."""
    import llvmlite
    import llvmlite.binding as llvm

    h = hashlib.sha256()
    for rel in _OWN_SOURCES:
        data = (_PACKAGE / rel).read_bytes()
        h.update(rel.encode() + b"\0" + len(data).to_bytes(8, "little") + data)
    for part in (_numba_version(), llvmlite.__version__,
                 llvm.get_process_triple(), llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()):
        h.update(part.encode() + b"\0")
    return h.hexdigest()


def cache_dir():
    """Directory of the cached object code (see the module docstring)."""
    env = os.environ.get("FLOTILLA_KERNEL_CACHE")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent / "__pycache__"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here
    except OSError:
        pass
    return Path.home() / ".cache" / "flotilla"


def cache_file(key=None):
    """Path of the object code for ``key`` (default: the current sources' key)."""
    return cache_dir() / f"ssa_kernel-{(key or _key())[:32]}.o"


def build_object():
    """Compile the kernel's C entry with numba; returns the object code (bytes). Imports numba."""
    import llvmlite.binding as llvm
    import numba
    from numba import carray, types

    if numba.config.DISABLE_JIT:
        raise KernelBuildError(f"NUMBA_DISABLE_JIT=1 and no cached SSA kernel at {cache_file()}: "
                               "run once without it to build the kernel")
    from . import kernel

    i64, f64 = types.int64, types.float64
    p_i64, p_f64 = types.CPointer(types.int64), types.CPointer(types.float64)
    p_u64, p_i32 = types.CPointer(types.uint64), types.CPointer(types.int32)
    sig = types.void(i64, i64, i64, i64, i64, i64,
                     p_i64, p_i64, p_i64, p_f64, p_f64, p_f64, p_f64, p_f64, f64, f64,
                     p_u64, p_u64, p_f64, p_f64, p_i32, p_f64, p_f64, p_i64, p_i64, p_f64, p_i64,
                     p_i64, p_f64)
    run = kernel.run_replicas

    @numba.cfunc(sig, nogil=True, error_model="numpy", boundscheck=False)
    def entry(R, M, E, P, stride, n_table, x0, e_i, e_j, k_ji, k_ij, b, table, times, after, horizon,
              states, zke, zwe, zfe, grid, integ, integ_sq, events, events_after, reached, stop, x, scratch):
        sc = carray(scratch, (3 * E,))
        run(carray(x0, (R, M)), carray(e_i, (E,)), carray(e_j, (E,)), carray(k_ji, (E,)), carray(k_ij, (E,)),
            carray(b, (E,)), carray(table, (n_table,)), stride, carray(times, (P,)), after, horizon,
            carray(states, (R, 4)), carray(zke, (256,)), carray(zwe, (256,)), carray(zfe, (256,)),
            carray(grid, (R, P, M)), carray(integ, (R, M)), carray(integ_sq, (R, M)), carray(events, (R,)),
            carray(events_after, (R,)), carray(reached, (R,)), carray(stop, (1,)), carray(x, (M,)),
            sc[:E], sc[E:2 * E], sc[2 * E:])

    library = entry._library
    codegen = library._codegen
    module = llvm.parse_assembly(str(library._final_module))
    # Only the entry point stays visible: everything else is internal, so that
    # what nothing calls (numba's error paths, reference counting) is dropped.
    for fn in module.functions:
        if not fn.is_declaration:
            if fn.name == entry.native_name:
                fn.name = _ENTRY
            else:
                fn.linkage = "internal"
    for var in module.global_variables:
        if not var.is_declaration:
            var.linkage = "internal"
    for _ in range(2):
        pm, pb = codegen._module_pass_manager()
        pm.add_global_dead_code_eliminate_pass()
        pm.run(module, pb)
    module.verify()
    used = {fn.name for fn in module.functions if fn.is_declaration and not fn.name.startswith("llvm.")}
    used |= {var.name for var in module.global_variables if var.is_declaration}
    unknown = sorted(used - _ALLOWED_EXTERNALS)
    if unknown:
        raise KernelBuildError(f"the SSA kernel's object code needs {', '.join(unknown)} from outside "
                               "(it must allocate and raise nothing): fix ground_station/sim/kernel.py")
    return codegen._tm.emit_object(module)


def _write_atomic(path, data):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_LOCK = threading.Lock()
_LOADED = {}


def kernel():
    """The native kernel as a ctypes function (built and cached on first use)."""
    with _LOCK:
        if "fn" not in _LOADED:
            _LOADED["fn"] = _load()
        return _LOADED["fn"]


def _load():
    import llvmlite.binding as llvm

    path = cache_file()
    try:
        obj = path.read_bytes()
    except FileNotFoundError:
        obj = build_object()
        try:
            _write_atomic(path, obj)
        except OSError as err:
            raise KernelBuildError(f"{path.parent}: cannot cache the SSA kernel ({err.strerror}); "
                                   "set FLOTILLA_KERNEL_CACHE to a writable directory") from None
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), llvm.Target.from_default_triple()
                                        .create_target_machine())
    libc = ctypes.CDLL(None)
    for name in sorted(_ALLOWED_EXTERNALS):  # resolved from this process, as numba resolves them
        llvm.add_symbol(name, ctypes.cast(getattr(libc, name), ctypes.c_void_p).value)
    engine.add_object_file(llvm.ObjectFileRef.from_data(obj))
    engine.finalize_object()
    address = engine.get_function_address(_ENTRY)
    if not address:
        raise KernelBuildError(f"{path}: no {_ENTRY} in the cached SSA kernel; delete the file")
    _LOADED["engine"] = engine  # the code lives as long as its engine
    return ctypes.CFUNCTYPE(None, *_c_args())(address)
