"""The kernels' compiler: numba, configured once, or the same kernels compiled ahead of time.

Every sre kernel is a plain Python function decorated with :func:`kernel` (numba's ``njit``
options). The decorator imports nothing: a :class:`Kernel` runs, per call,

- the **ahead-of-time** build of the same function, when ``scripts/build_kernels.py`` has
  built one for this checkout (``sre/_aot*.so`` and ``sre/_aot_index.json``: ``make setup``
  does it when a C compiler is there) and the call's argument types match one of its
  signatures exactly; no numba is imported then, so a fresh process's first analysis does
  not pay numba's import and set-up (about 0.5 s; :mod:`tests.bench.bench_cold`);
- else numba's JIT dispatcher (machine code loaded from numba's cache, or compiled), imported
  on the first such call.

The build is used only when it matches this checkout and machine: the same Python, numpy and
CPU (the flags of ``/proc/cpuinfo``; the code is compiled for the host CPU, as numba's JIT
does), and the same source of every ``sre`` module (a hash of each file), else the kernels
fall back to the JIT with no error. ``SRE_KERNELS=jit`` forces the JIT, ``SRE_KERNELS=aot``
makes a missing or stale build an error (:func:`kernel_status` says which is in use, and why).
A loop over independent rows runs on several threads through :func:`parallel_for` (the
kernel takes its row range; the GIL is released while it runs), not numba's ``prange``, which
the ahead-of-time compiler cannot build: both builds then split the work alike and give the
same numbers. Its threads: ``NUMBA_NUM_THREADS``, else the CPUs this process may use.

Indexing habit of the kernels: numba gives a *signed* index Python's meaning, so every
``a[i]`` with an ``int64`` ``i`` it cannot prove >= 0 (a loop from a run's start, an index
read from an array) costs a compare and a select, and in an inner loop over a contiguous
run that select stops LLVM from vectorising it. Where an index is >= 0 by construction, the
kernels index with it as unsigned (``range(np.uint64(lo), np.uint64(hi))``, ``a[np.uint64(i)]``,
or a slice that starts at the offset). Measured 2026-12-21 (one process, old and new
alternated): a masked sum over a run of 53 points 7.3 -> 1.1 ns per point; the normal
averaging of the 260k sweep's 443k faces 505 -> 208 ms; the two triangulations of the 30k
sweep about 15 % (with their 8-slot layout, :mod:`sre._delaunay`, 20.3 -> 14.7 and 38.8 ->
28.4 ms); a terrain map's feasibility erosion 15 -> 6 ms per update. Mixing ``uint64`` and
``int64`` in arithmetic gives ``float64`` in numba: cast at the index, not the variable.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import os
import platform
import sys
import threading
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["Kernel", "borrow", "kernel", "kernel_status", "parallel_for", "numba_module", "value_key", "source_digest",
           "cpu_fingerprint", "AOT_MODULE", "AOT_INDEX"]

#: Name of the ahead-of-time extension module (in the ``sre`` package) and its index file.
AOT_MODULE = "_aot"
AOT_INDEX = Path(__file__).with_name("_aot_index.json")
#: Format of the index; a build with another is ignored.
AOT_FORMAT = 1

_REGISTRY: dict[str, "Kernel"] = {}
_LOCK = threading.RLock()
_NUMBA: Any = None
_AOT: dict[str, dict[tuple, Callable[..., Any]]] | None = None
_STATUS: dict[str, Any] | None = None
#: Python-level calls that went to the JIT: (kernel name, argument key); the build reads it.
JIT_CALLS: set[tuple[str, tuple]] = set()


def numba_module() -> Any:
    """numba, imported on first use (and taught that a :class:`Kernel` called in a kernel is its dispatcher)."""
    global _NUMBA
    if _NUMBA is not None:
        return _NUMBA
    with _LOCK:
        if _NUMBA is None:
            import numba
            from numba.core import types
            from numba.extending import typeof_impl

            @typeof_impl.register(Kernel)
            def _typeof_kernel(val: Kernel, c: Any) -> Any:   # a kernel calling a kernel: numba's dispatcher
                return types.Dispatcher(val.jit)

            _overload_borrow()
            _overload_trailing_zeros()
            _NUMBA = numba
    return _NUMBA


def borrow(a: np.ndarray) -> np.ndarray:
    """In a kernel: ``a`` without its reference count, for arrays that the kernel only reads and writes.

    numba counts references to every array variable; a helper inlined into a loop (``inline='always'``)
    that takes arrays then increments and decrements their counts, atomically, on every iteration
    (measured 2026-12-24: the lift of the 30k sweep's 53k triangles 5.2 -> 3.5 ms on one thread,
    against 3.9 ms for the ``prange`` loop it replaces, whose body numba runs on count-free views).
    A borrowed view must not outlive its array: never return it, nor store it. In Python it is ``a``.
    """
    return a


def _overload_borrow() -> None:
    """Teach numba :func:`borrow`: the same array struct with no owner (its increments are then no-ops)."""
    from numba.core import cgutils, types
    from numba.extending import intrinsic, overload

    @intrinsic
    def _borrowed(typingctx: Any, arr: Any) -> Any:
        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            src = context.make_array(sig.args[0])(context, builder, args[0])
            out = context.make_array(sig.return_type)(context, builder)
            out.meminfo = cgutils.get_null_value(out.meminfo.type)
            out.parent = cgutils.get_null_value(out.parent.type)
            for field in ("nitems", "itemsize", "data", "shape", "strides"):
                setattr(out, field, getattr(src, field))
            return out._getvalue()

        return arr(arr), codegen

    @overload(borrow, inline="always")
    def _borrow(a):  # noqa: ANN001, ANN202 - numba compares its parameters with the implementation's
        if isinstance(a, types.Array):
            return lambda a: _borrowed(a)
        return None


def trailing_zeros(z: int) -> int:
    """In a kernel: the number of trailing zero bits of the uint64 ``z`` (64 for 0), one instruction.

    numba's own intrinsic (``numba.cpython.unsafe.numbers``); in Python the same count.
    """
    z = int(z) & ((1 << 64) - 1)
    return ((z & -z).bit_length() - 1) if z else 64


def _overload_trailing_zeros() -> None:
    from numba.core import types
    from numba.cpython.unsafe.numbers import trailing_zeros as _tz
    from numba.extending import overload

    @overload(trailing_zeros, inline="always")
    def _trailing_zeros(z):  # noqa: ANN001, ANN202 - numba compares its parameters with the implementation's
        if isinstance(z, types.Integer):
            return lambda z: _tz(z)
        return None


class Kernel:
    """One sre kernel: the ahead-of-time build where it has this call's signature, else numba's JIT."""

    def __init__(self, py_func: Callable[..., Any], options: dict[str, Any]):
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self.options = {"cache": True, **options}
        #: what numba reads off a dispatcher-like global: ``inline='always'`` kernels are inlined into their callers
        self.targetoptions = {k: v for k, v in self.options.items() if k != "cache"}
        self.name = f"{py_func.__module__}:{py_func.__qualname__}"
        code = py_func.__code__
        defaults = py_func.__defaults__ or ()
        self._arity = code.co_argcount
        self._defaults = tuple(defaults)        # trailing defaults: a call without them gets them (one signature)
        self._jit: Any = None
        self._aot: dict[tuple, Callable[..., Any]] | None = None
        with _LOCK:
            _REGISTRY[self.name] = self

    @property
    def jit(self) -> Any:
        """numba's dispatcher of this kernel (imports numba on first use)."""
        if self._jit is None:
            numba = numba_module()
            with _LOCK:
                if self._jit is None:
                    opts = dict(self.options)
                    if os.environ.get("SRE_KERNELS_NO_CACHE"):      # the ahead-of-time build compiles afresh
                        opts["cache"] = False
                    self._jit = numba.njit(**opts)(self.py_func)
        return self._jit

    def __call__(self, *args: Any) -> Any:
        if len(args) < self._arity and self._defaults:
            args = args + self._defaults[len(self._defaults) - (self._arity - len(args)):]
        table = self._aot
        if table is None:
            table = self._aot = _aot_table().get(self.name, {})
        if table:
            try:
                fn = table.get(value_key(args))
            except TypeError:            # an argument the build has no type for
                fn = None
            if fn is not None:
                return fn(*args)
        if _RECORD:
            try:
                JIT_CALLS.add((self.name, value_key(args)))
            except TypeError:
                pass
        return self.jit(*args)

    def __repr__(self) -> str:
        return f"<sre kernel {self.name}>"


_RECORD = bool(os.environ.get("SRE_KERNELS_RECORD"))


def kernel(fn: Callable[..., Any] | None = None, **options: Any) -> Any:
    """Decorator: ``fn`` as a :class:`Kernel` with numba ``njit`` ``options`` (``cache=True`` by default)."""
    if fn is not None:
        return Kernel(fn, options)
    return lambda f: Kernel(f, options)


# --- rows on several threads ---

def kernel_threads() -> int:
    """Threads of :func:`parallel_for`: ``NUMBA_NUM_THREADS``, else the CPUs this process may use."""
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:                     # not Linux
        return max(1, os.cpu_count() or 1)


_POOL: Any = None


class _Chunk:
    """One row range of a :func:`parallel_for`, run once by whichever thread claims it first."""

    __slots__ = ("fn", "args", "lo", "hi", "claimed", "done", "error")

    def __init__(self, fn: Callable[..., Any], args: tuple, lo: int, hi: int):
        self.fn, self.args, self.lo, self.hi = fn, args, lo, hi
        self.claimed = threading.Lock()
        self.done = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        if not self.claimed.acquire(blocking=False):
            return
        try:
            self.fn(*self.args, self.lo, self.hi)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller
            self.error = exc
        finally:
            self.done.set()


#: Ranges per thread of a :func:`parallel_for`: a thread that gets its CPU late (the pipeline's
#: other stages run beside the kernels) leaves its later ranges to the others.
RANGES_PER_THREAD = 4


def parallel_for(fn: Callable[..., Any], n: int, *args: Any, grain: int = 4096) -> None:
    """``fn(*args, lo, hi)`` over the rows [0, n), split into up to :data:`RANGES_PER_THREAD` x
    :func:`kernel_threads` ranges of >= ``grain`` rows.

    The calling thread runs the first range, then any range no pool thread has started, then
    waits for the rest; ``fn`` must write disjoint rows (and release the GIL to gain anything).
    Ranges are contiguous and in order, so a kernel whose rows are independent gives the same
    result on any number of threads. An exception in a range is raised here.
    """
    global _POOL
    threads = kernel_threads()
    parts = min(threads * RANGES_PER_THREAD, max(1, n // max(1, grain))) if threads > 1 else 1
    if parts <= 1:
        fn(*args, 0, n)
        return
    bounds = [n * q // parts for q in range(parts + 1)]
    chunks = [_Chunk(fn, args, bounds[q], bounds[q + 1]) for q in range(parts)]
    if _POOL is None:
        with _LOCK:
            if _POOL is None:
                from concurrent.futures import ThreadPoolExecutor

                _POOL = ThreadPoolExecutor(max_workers=max(1, kernel_threads() - 1), thread_name_prefix="sre-rows")
    for c in chunks[1:]:
        _POOL.submit(c.run)
    for c in chunks:
        c.run()
    for c in chunks:
        c.done.wait()
        if c.error is not None:
            raise c.error


# --- argument keys: the exact numba type of each argument, from the value alone (no numba) ---

_SCALARS = {bool: "bool", float: "float64"}


def value_key(args: tuple) -> tuple:
    """The key of ``args``' numba types (``numba.typeof`` of each, as :func:`type_key` writes them).

    Arrays: (dtype, ndim, layout 'C'/'F'/'A', writeable; numba types an unaligned array as aligned too);
    scalars: numba's type name; tuples:
    ('t', keys...). Raises TypeError for a value numba would type otherwise (so the caller uses the JIT).
    """
    return tuple(_vkey(a) for a in args)


def _vkey(a: Any) -> Any:
    if isinstance(a, np.ndarray):
        f = a.flags
        layout = "C" if f.c_contiguous else ("F" if f.f_contiguous else "A")
        if not a.dtype.isnative or a.dtype.fields is not None or a.dtype.hasobject:
            raise TypeError("no key for this dtype")
        return (a.dtype.str, a.ndim, layout, bool(f.writeable))
    t = type(a)
    if t is bool:
        return "bool"
    if t is int:
        return "int64" if -(1 << 63) <= a < (1 << 63) else "uint64"
    if t is float:
        return "float64"
    if isinstance(a, np.generic) and not isinstance(a, (np.void, np.object_, np.str_, np.bytes_)):
        return "bool" if t is np.bool_ else np.dtype(t).name
    if t is tuple:
        return ("t",) + tuple(_vkey(x) for x in a)
    if a is None:
        return "none"
    raise TypeError(f"no key for {t.__name__}")


def type_key(ty: Any) -> Any:
    """The key of one numba type, as :func:`value_key` computes it from a value (the build's side)."""
    from numba.core import types
    from numba.np.numpy_support import as_dtype

    if isinstance(ty, types.Array):
        return (as_dtype(ty.dtype).str, ty.ndim, ty.layout, bool(ty.mutable))
    if isinstance(ty, types.Boolean):
        return "bool"
    if isinstance(ty, (types.Integer, types.Float)):
        return ty.name
    if isinstance(ty, types.BaseTuple):
        return ("t",) + tuple(type_key(t) for t in ty.types)
    if isinstance(ty, types.NoneType):
        return "none"
    raise TypeError(f"no key for numba type {ty}")


def key_type(key: Any) -> Any:
    """The numba type of one argument key (inverse of :func:`type_key`)."""
    from numba.core import types
    from numba.np.numpy_support import from_dtype

    if isinstance(key, tuple) and key and key[0] == "t":
        items = [key_type(k) for k in key[1:]]
        return types.Tuple(items) if len(set(items)) != 1 else types.UniTuple(items[0], len(items))
    if isinstance(key, tuple):
        dtype, ndim, layout, writeable = key
        return types.Array(from_dtype(np.dtype(dtype)), ndim, layout, readonly=not writeable)
    if key == "bool":
        return types.boolean
    if key == "none":
        return types.none
    return getattr(types, key)


def _tuplify(x: Any) -> Any:
    return tuple(_tuplify(v) for v in x) if isinstance(x, list) else x


# --- the ahead-of-time build: is it there, and does it match this checkout and machine? ---

def source_digest() -> dict[str, str]:
    """blake2b of every ``.py`` file of the ``sre`` package, by path relative to it."""
    root = Path(__file__).parent
    out = {}
    for p in sorted(root.rglob("*.py")):
        out[p.relative_to(root).as_posix()] = hashlib.blake2b(p.read_bytes(), digest_size=16).hexdigest()
    return out


def cpu_fingerprint() -> str:
    """This machine's architecture, CPU model and feature flags (``/proc/cpuinfo``), hashed; '' if unknown."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""
    model = flags = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "CPU part") and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = " ".join(sorted(value.split()))
        if model and flags:
            break
    if not flags:
        return ""
    return hashlib.blake2b(f"{platform.machine()}|{model}|{flags}".encode(), digest_size=16).hexdigest()


def build_identity() -> dict[str, Any]:
    """What a build must match to be used (the index records it)."""
    return {"format": AOT_FORMAT, "python": sys.version.split()[0], "implementation": sys.implementation.cache_tag,
            "numpy": np.__version__, "cpu": cpu_fingerprint(), "sources": source_digest()}


def index_mismatch(index: dict[str, Any]) -> str | None:
    """Why a build's index does not fit this checkout and machine (None when it does)."""
    identity = build_identity()
    for field in ("format", "python", "implementation", "numpy", "cpu"):
        if index.get(field) != identity[field]:
            return f"built for another {field} ({index.get(field)!r}, here {identity[field]!r})"
    if index.get("sources") != identity["sources"]:
        changed = sorted(set(index.get("sources", {}).items()) ^ set(identity["sources"].items()))
        return f"stale: sre sources changed since the build ({', '.join(sorted({c[0] for c in changed}))})"
    return None


def _aot_table() -> dict[str, dict[tuple, Callable[..., Any]]]:
    global _AOT, _STATUS
    if _AOT is not None:
        return _AOT
    with _LOCK:
        if _AOT is None:
            table, status = _load_aot()
            _STATUS = status
            if status["kernels"] == "aot-required" and not table:
                raise RuntimeError(f"SRE_KERNELS=aot but the ahead-of-time kernels are not usable: {status['reason']}")
            _AOT = table
    return _AOT


#: The values of ``SRE_KERNELS`` (any other is taken as ``auto``, with a warning).
KERNEL_SETTINGS = ("auto", "jit", "aot")


def _load_aot() -> tuple[dict[str, dict[tuple, Callable[..., Any]]], dict[str, Any]]:
    wanted = os.environ.get("SRE_KERNELS", "auto").strip().lower() or "auto"
    if wanted not in KERNEL_SETTINGS:
        import warnings

        warnings.warn(f"SRE_KERNELS={wanted!r} is not one of {', '.join(KERNEL_SETTINGS)}: taken as auto",
                      RuntimeWarning, stacklevel=2)
        wanted = "auto"
    status: dict[str, Any] = {"kernels": "aot-required" if wanted == "aot" else wanted, "aot": False,
                              "index": str(AOT_INDEX)}
    if wanted == "jit" or os.environ.get("SRE_KERNELS_NO_CACHE"):
        status["reason"] = "SRE_KERNELS=jit" if wanted == "jit" else "building"
        return {}, status
    try:
        index = json.loads(AOT_INDEX.read_text())
    except FileNotFoundError:
        status["reason"] = "not built (scripts/build_kernels.py)"
        return {}, status
    except (OSError, ValueError) as exc:
        status["reason"] = f"unreadable index: {exc}"
        return {}, status
    why = index_mismatch(index)
    if why is not None:
        status["reason"] = why
        return {}, status
    try:
        mod = importlib.import_module(f"{__package__}.{AOT_MODULE}")
    except ImportError as exc:
        status["reason"] = f"the extension does not import: {exc}"
        return {}, status
    table: dict[str, dict[tuple, Callable[..., Any]]] = {}
    for name, entries in index["kernels"].items():
        table[name] = {_tuplify(key): getattr(mod, symbol) for key, symbol in entries}
    status.update(aot=True, reason="built for this checkout and machine",
                  signatures=sum(len(v) for v in table.values()))
    return table, status


def kernel_status() -> dict[str, Any]:
    """Which kernels run: ``aot`` (bool), ``reason``, ``kernels`` (the SRE_KERNELS setting), ``signatures``."""
    _aot_table()
    assert _STATUS is not None
    return dict(_STATUS)


def _reset_for_tests() -> None:
    """Forget the loaded build (tests that change SRE_KERNELS or the index)."""
    global _AOT, _STATUS
    with _LOCK:
        _AOT = None
        _STATUS = None
        for k in _REGISTRY.values():
            k._aot = None
