"""The CSS tracker. Importing it first points numba's kernel cache at a folder named by the
sources (tracker.numba_cache), before any kernel is defined."""

from tracker.numba_cache import configure as _configure_numba_cache

_configure_numba_cache()
