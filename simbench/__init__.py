"""The synthetic benchmark. Its kernels share the tracker's source-keyed numba cache
(tracker.numba_cache), configured by importing tracker first."""

import tracker as _tracker  # noqa: F401  (configures the numba cache before simbench's kernels)
