"""The one error type for bad user input, shared by the tracker and the benchmark CLI.

Its message is one line naming the file, the field and what is allowed; the CLI prints it and
exits with status 2, without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input: `source` (a file or a flag), `field` (a key path) and what is allowed."""

    def __init__(self, source: str | Path, field: str, allowed: str):
        self.source, self.field, self.allowed = str(source), field, allowed
        super().__init__(f"{self.source}: {field}: {allowed}")

    def __reduce__(self):
        # A worker process's error must cross back to the runner whole (the default rebuilds an
        # exception from its one message argument, which this constructor does not take).
        return type(self), (self.source, self.field, self.allowed)
