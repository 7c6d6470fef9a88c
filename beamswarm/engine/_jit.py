"""The decorator of every engine kernel: ``numba.njit(cache=True, nogil=True)`` with a cache
that goes stale when *any* kernel source changes.

numba's on-disk cache of a function is keyed by the function's own bytecode and stamped with
its own file only, so a kernel that calls (and compiles in) a helper of another file would
keep its stale machine code after an edit of that helper. The engine's kernels live in
:data:`KERNEL_FILES`; their cache index is stamped with a digest of all of those files'
contents (:func:`source_stamp`), so editing any of them, a comment included, recompiles every
kernel on its next call. The cache folder is numba's usual one (``__pycache__`` beside the
source, or ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import numba
from numba.core import caching, types
from numba.core.registry import CPUDispatcher

_HERE = Path(__file__).resolve().parent


def kernel_files() -> tuple[Path, ...]:
    """The engine's kernel sources: ``_kernels/*.py``, the normals and this file."""
    return tuple(sorted((_HERE / "_kernels").glob("*.py"))) + (_HERE / "_normal.py", _HERE / "_jit.py")


#: Source files whose contents stamp every kernel's cache.
KERNEL_FILES = kernel_files()


@functools.lru_cache(maxsize=None)
def _file_digest(path: str, st_mtime: float, st_size: int) -> bytes:
    # (mtime, size) in the key only so that a file changed while the process runs is read again
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).digest()


def source_stamp(paths=None) -> str:
    """SHA-256 over the names and contents of ``paths`` (default :data:`KERNEL_FILES`)."""
    h = hashlib.sha256()
    for path in KERNEL_FILES if paths is None else paths:
        path = os.fspath(path)
        st = os.stat(path)
        h.update(os.path.basename(path).encode() + b"\0")
        h.update(_file_digest(path, st.st_mtime, st.st_size))
    return h.hexdigest()


class _AllKernelsStamp:
    """Locator mixin: the cache is fresh only for the current contents of every kernel file."""

    def get_source_stamp(self):
        return source_stamp()


class _UserProvidedLocator(_AllKernelsStamp, caching.UserProvidedCacheLocator):
    pass


class _InTreeLocator(_AllKernelsStamp, caching.InTreeCacheLocator):
    pass


class _UserWideLocator(_AllKernelsStamp, caching.UserWideCacheLocator):
    pass


class _KernelCacheImpl(caching.CompileResultCacheImpl):
    _locator_classes = [_UserProvidedLocator, _InTreeLocator, _UserWideLocator]


class KernelCache(caching.FunctionCache):
    """numba's function cache with the locators above, loading without the registry refresh.

    numba's ``load_overload`` first refreshes the target context: it imports and installs
    every lowering registry (about 80 modules), 0.2-0.3 s on the first call of a process,
    although machine code loaded from the cache is never lowered again. Here a load
    initialises only the runtime (NRT) that the loaded code links against; a miss compiles
    through numba's pipeline, which refreshes the contexts itself.
    """

    _impl_class = _KernelCacheImpl

    def load_overload(self, sig, target_context):
        from numba.core.runtime import rtsys

        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)


class KernelDispatcher(CPUDispatcher):
    """numba's CPU dispatcher, typing a call from compiled code on its arguments' plain types.

    numba compiles a callee once per *literal* argument type it is called with (``f(x, 0)``
    and ``f(x, i)`` are two specialisations, ``f(x, True)`` and ``f(x, False)`` two more),
    each a full compile of the callee and of everything it calls. The kernels read no
    argument as a compile-time constant (sizes that must be constant come from the types,
    :func:`beamswarm.engine._kernels.bulk.bulk_pass`), so a call is typed on
    ``types.unliteral`` of its arguments: one specialisation per call signature, a literal
    converted at the call. The machine code is the same: the callee is linked into its caller
    and optimised there with the constant in view.
    """

    def get_call_template(self, args, kws):
        return super().get_call_template(tuple(types.unliteral(a) for a in args),
                                         {k: types.unliteral(v) for k, v in kws.items()})


def kernel(func=None, *, parallel=False, fastmath=False):
    """``numba.njit(cache=True, nogil=True, ...)`` whose cache is stamped by :data:`KERNEL_FILES`.

    Use as ``@kernel`` or ``@kernel(parallel=True)``; the function must live in one of
    :data:`KERNEL_FILES` (checked, so that no kernel escapes the stamp).
    """
    def wrap(f):
        path = Path(f.__code__.co_filename).resolve()
        if path not in KERNEL_FILES:
            raise RuntimeError(f"kernel {f.__qualname__}: {path} is not one of the engine's KERNEL_FILES")
        dispatcher = numba.njit(cache=True, nogil=True, parallel=parallel, fastmath=fastmath)(f)
        dispatcher.__class__ = KernelDispatcher  # a subclass that adds no state
        dispatcher._cache = KernelCache(dispatcher.py_func)
        return dispatcher

    return wrap if func is None else wrap(func)
