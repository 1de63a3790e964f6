"""Search algorithms over a TrackingProblem, by name: what a variant's `algorithm` key selects.

Each entry pairs the algorithm's frozen settings dataclass (validated from a variant's [search]
table) with its Tracker class; all share tracker.search.base's interface and budget semantics.
"""

from __future__ import annotations

from types import MappingProxyType

from tracker.search.css import CSSConfig, CSSTracker
from tracker.search.mht import MHTConfig, MHTTracker
from tracker.search.particle_filters import APFConfig, APFTracker, CondensationConfig, CondensationTracker
from tracker.search.single import SingleConfig, SingleTracker

ALGORITHMS = MappingProxyType({
    "single": (SingleConfig, SingleTracker),
    "css": (CSSConfig, CSSTracker),
    "mht": (MHTConfig, MHTTracker),
    "condensation": (CondensationConfig, CondensationTracker),
    "apf": (APFConfig, APFTracker),
})
