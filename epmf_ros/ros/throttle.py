"""One log line per problem per period, for a node that meets the same bad input at sensor rate; Python's
warnings sent there too."""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

WARN_PERIOD = 5.0  # s between two warnings about the same problem


class Throttle:
    """At most one log line per problem per period; the problem is the message without its numbers."""

    def __init__(self, log: Any, period: float = WARN_PERIOD):
        self.log, self.period, self.last = log, period, {}

    def warn(self, message: str) -> None:
        key = "".join(c for c in message if not c.isdigit())
        now = time.monotonic()
        if now - self.last.get(key, -self.period) >= self.period:
            self.last[key] = now
            self.log.warning(message)


class LoggedWarnings:
    """Python's warnings (numpy's RuntimeWarnings, any other) to a Throttle instead of raw to stderr, while
    this object is installed. `warnings.showwarning` is the process's, not the node's: `restore` gives back
    what was there before, unless someone has replaced it since (then theirs stays)."""

    def __init__(self, throttle: Throttle) -> None:
        self.throttle = throttle
        self.previous = warnings.showwarning
        warnings.showwarning = self.show

    def show(self, message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: Any = None, line: str | None = None) -> None:
        self.throttle.warn(f"{category.__name__}: {message} ({Path(filename).name}:{lineno})")

    def restore(self) -> None:
        """Idempotent: the hook before this one back in place, if this one is still the process's."""
        if warnings.showwarning == self.show:
            warnings.showwarning = self.previous
