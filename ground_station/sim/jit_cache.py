"""numba's on-disk cache, keyed on the sources a kernel compiles in from other files.

``numba.njit(cache=True)`` stamps a cache entry with a hash of the decorated
function's *own* file only. The SSA kernel inlines the rate function from
``model/rates.py`` and the random draws from ``sim/prng.py``, so with plain
``cache=True`` an edit to either would leave a stale compiled kernel on disk.

:func:`njit_cached` compiles like ``numba.njit(**options)`` and caches with
numba's own machinery (same cache directory, same ``NUMBA_CACHE_DIR``
handling, same file format), but its locator's source stamp also covers the
content of every module listed in ``depends_on``. When any of them changes,
numba sees a changed stamp and recompiles, exactly as when the kernel's own
file changes. Nothing is written or deleted at import time.
"""

import hashlib
from pathlib import Path

import numba
from numba.core.caching import CompileResultCacheImpl, FunctionCache


def source_digest(modules):
    """SHA-256 (hex) over the source text of ``modules``, in the order given."""
    h = hashlib.sha256()
    for mod in modules:
        data = Path(mod.__file__).read_bytes()
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def _cache_class(modules):
    """A numba FunctionCache whose source stamp also covers ``modules``."""
    digest = source_digest(modules)

    class _Locator:
        """Wraps the locator numba would pick; only the source stamp changes."""

        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            # Cache path, disambiguator, _py_file, ...: exactly as numba's own locator.
            return getattr(self._inner, name)

        def get_source_stamp(self):
            # numba reads this once per function, when the dispatcher is created (at import).
            return (self._inner.get_source_stamp(), digest)

        @classmethod
        def from_function(cls, py_func, py_file):
            for base in CompileResultCacheImpl._locator_classes:
                inner = base.from_function(py_func, py_file)
                if inner is not None:
                    return cls(inner)
            return None

    class _Impl(CompileResultCacheImpl):
        _locator_classes = [_Locator]

    class _Cache(FunctionCache):
        _impl_class = _Impl

    return _Cache


def njit_cached(*, depends_on, **options):
    """``numba.njit(**options)`` with an on-disk cache that is also keyed on ``depends_on``.

    ``depends_on`` is a sequence of modules whose code the function compiles
    in (inlined or called ``njit`` functions defined in other files).
    """
    cache_class = _cache_class(tuple(depends_on))

    def wrap(fn):
        dispatcher = numba.njit(**options)(fn)
        if not hasattr(dispatcher, "py_func"):  # NUMBA_DISABLE_JIT=1: plain Python, nothing to cache
            return dispatcher
        # What Dispatcher.enable_caching() does, with our cache class.
        dispatcher._cache = cache_class(dispatcher.py_func)
        return dispatcher

    return wrap
