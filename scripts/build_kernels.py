"""Build sre's numba kernels ahead of time into one extension module (``sre/_aot*.so``).

A fresh process that finds this build (and its index, ``sre/_aot_index.json``, matching the
checkout and machine: :mod:`sre._numba`) runs its first analysis without importing numba:
numba's import and set-up are about 0.5 s (``python -m tests.bench.bench_cold``).

    python scripts/build_kernels.py CALLS.json     # what scripts/precompile.py runs

``CALLS.json`` lists the (kernel, argument key) pairs that a workload called (``SRE_KERNELS_RECORD=1``;
:func:`scripts.precompile.record`); each becomes one exported function, compiled with numba's
ahead-of-time compiler (``numba.pycc``, which needs a C compiler and Python's headers) for the
host CPU with the kernel's own options (``nogil``: the GIL is released as in the JIT; ``fastmath``);
loops over ``prange`` run on one thread there. The module and the index are written to a
temporary folder and moved into place (a running process keeps the old file open). Set
``SRE_KERNELS_NO_CACHE=1`` (this script's caller does): every kernel is then compiled afresh
from its source, not loaded from numba's cache (linking needs their LLVM IR).
"""

from __future__ import annotations

import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def build(calls: list[tuple[str, tuple]], out_dir: Path) -> dict:
    """Compile every (kernel name, argument key) of ``calls`` into ``out_dir``; return the index written."""
    from numba.core import codegen, cpu
    from numba.core.compiler import Flags
    from numba.pycc import CC
    import numba.pycc.compiler as pycc_compiler

    from sre import _numba as kn

    kn.numba_module()
    for name, _ in calls:
        importlib.import_module(name.split(":")[0])
    registry = kn._REGISTRY
    by_func = {k.py_func: k for k in registry.values()}
    plain = pycc_compiler.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, **kw):  # noqa: A002
        """pycc compiles every export with one set of flags: give each its kernel's own (nogil, fastmath)."""
        k = by_func[func]
        own = Flags()
        options = {key: v for key, v in k.options.items() if key in ("nogil", "fastmath", "error_model", "boundscheck")}
        options["nopython"] = True
        cpu.CPUTargetOptions.parse_as_flags(own, options)
        own.no_compile = flags.no_compile
        own.nrt = flags.nrt
        return plain(typingctx, targetctx, func, args, return_type, own, locals, **kw)

    pycc_compiler.compile_extra = compile_extra
    # the host CPU's features, as numba's JIT uses them (pycc otherwise takes the CPU model's defaults)
    codegen.AOTCPUCodegen._customize_tm_features = lambda self: self._get_host_cpu_features()

    cc = CC(kn.AOT_MODULE)
    cc.target_cpu = "host"
    cc.output_dir = str(out_dir)
    cc.verbose = False
    kernels: dict[str, list] = {}
    for i, (name, key) in enumerate(sorted(calls, key=repr)):
        symbol = f"k{i}"
        argtypes = tuple(kn.key_type(x) for x in key)
        cc.export(symbol, argtypes)(registry[name].py_func)
        kernels.setdefault(name, []).append([key, symbol])
    cc.compile()
    index = {**kn.build_identity(), "kernels": kernels}
    (out_dir / kn.AOT_INDEX.name).write_text(json.dumps(index, indent=1, sort_keys=True))
    return index


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        sys.stderr.write(__doc__)
        return 2
    if not os.environ.get("SRE_KERNELS_NO_CACHE"):
        sys.stderr.write("build_kernels: set SRE_KERNELS_NO_CACHE=1 (every kernel compiled from its source)\n")
        return 2
    t0 = time.perf_counter()
    from sre import _numba as kn

    calls = [(name, kn._tuplify(key)) for name, key in json.loads(Path(argv[0]).read_text())]

    target = kn.AOT_INDEX.parent
    with tempfile.TemporaryDirectory(prefix=".aot-build-", dir=target) as tmp:
        index = build(calls, Path(tmp))
        built = [p for p in Path(tmp).iterdir() if p.name.startswith(kn.AOT_MODULE + ".") and p.suffix == ".so"]
        if len(built) != 1:
            sys.stderr.write(f"build_kernels: expected one extension module, found {built}\n")
            return 1
        for old in target.glob(kn.AOT_MODULE + ".*.so"):
            if old.name != built[0].name:
                old.unlink()
        os.replace(built[0], target / built[0].name)
        os.replace(Path(tmp) / kn.AOT_INDEX.name, kn.AOT_INDEX)
    n = sum(len(v) for v in index["kernels"].values())
    sys.stdout.write(f"build_kernels: {n} signatures of {len(index['kernels'])} kernels ahead of time "
                     f"in {time.perf_counter() - t0:.1f} s\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
