"""Search algorithms over a TrackingProblem, by name: what a variant's `algorithm` key selects.

Each entry is an Algorithm: the algorithm's frozen settings dataclass (a variant's [search] table)
and its Tracker class; all share tracker.search.base's interface and budget semantics.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import NamedTuple

from tracker.search.css import CSSConfig, CSSTracker
from tracker.search.mht import MHTConfig, MHTTracker
from tracker.search.particle_filters import APFConfig, APFTracker, CondensationConfig, CondensationTracker
from tracker.search.single import SingleConfig, SingleTracker


class Algorithm(NamedTuple):
    """A search algorithm: `settings`, its settings dataclass; `tracker`, its Tracker class."""

    settings: type
    tracker: type


ALGORITHMS = MappingProxyType({
    "single": Algorithm(SingleConfig, SingleTracker),
    "css": Algorithm(CSSConfig, CSSTracker),
    "mht": Algorithm(MHTConfig, MHTTracker),
    "condensation": Algorithm(CondensationConfig, CondensationTracker),
    "apf": Algorithm(APFConfig, APFTracker),
})
