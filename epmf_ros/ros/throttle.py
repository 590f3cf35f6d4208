"""One log line per problem per period, for a node that meets the same bad input at sensor rate."""

from __future__ import annotations

import time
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
