"""Stamps that cannot be right, caught before they reach the synchroniser.

`ApproximateSync` takes the newest stamp it has seen as the time, so one message from a clock that runs ahead
(a camera 10 s fast, one cloud stamped in the next century) would make every later cloud look late: matched
before its images arrive, or taken for a bag loop. The node asks this guard first. The reference is the
LiDAR's clock: the last accepted cloud's stamp, extrapolated by the wall time since it came.

- an image stamped (after its camera's time offset) more than `tolerance` ahead of the reference, or behind
  the last cloud, is dropped, and the warning names its topic and how far off it is;
- a cloud more than `tolerance` ahead of the reference is dropped, unless `confirm` such clouds in a row keep
  time with each other: then the LiDAR's clock did jump forward, and that is the new time base;
- a cloud more than `tolerance` behind the last one is dropped too, unless the previous cloud was dropped for
  the same and this one keeps time with it: then time restarted (a bag loop), and that is the new time base.
  One bad stamp (a driver's unset 0) costs that cloud alone, never the clouds after it.
Pure Python and the monotonic clock the caller passes in, so it is tested without ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from epmf_ros.base.system import NS_PER_S


class Action(str, Enum):
    ACCEPT = "accept"
    DROP = "drop"
    RESYNC = "resync"  # accept, after forgetting everything waiting: the time base changed


@dataclass(frozen=True)
class Verdict:
    action: Action
    reason: str = ""  # the warning, for DROP and RESYNC


ACCEPT = Verdict(Action.ACCEPT)


class StampGuard:
    def __init__(self, lidar_topic: str, tolerance: float = 1.0, confirm: int = 3):
        self.lidar_topic = lidar_topic
        self.tolerance_ns = round(tolerance * NS_PER_S)
        self.confirm = confirm
        self._last: tuple[int, int] | None = None  # (accepted cloud stamp, monotonic ns it came at)
        self._ahead: list[tuple[int, int]] = []  # clouds dropped for running ahead, in a row
        # the last cloud, when it was dropped for lying far behind
        self._behind: tuple[int, int] | None = None

    def reference(self, monotonic_ns: int) -> int | None:
        """The LiDAR's clock now: None before the first cloud."""
        if self._last is None:
            return None
        stamp, at = self._last
        return stamp + max(monotonic_ns - at, 0)

    def cloud(self, stamp_ns: int, monotonic_ns: int) -> Verdict:
        reference = self.reference(monotonic_ns)
        if reference is None:
            return self._accept(stamp_ns, monotonic_ns, ACCEPT)
        last = self._last[0]
        if stamp_ns < last - self.tolerance_ns:
            return self._behind_cloud(stamp_ns, monotonic_ns, last)
        self._behind = None
        ahead = stamp_ns - reference
        if ahead <= self.tolerance_ns:
            return self._accept(stamp_ns, monotonic_ns, ACCEPT)
        if self._ahead and not self._keeps_time(stamp_ns, monotonic_ns):
            self._ahead.clear()
        self._ahead.append((stamp_ns, monotonic_ns))
        if len(self._ahead) >= self.confirm:
            return self._accept(stamp_ns, monotonic_ns, Verdict(Action.RESYNC, (
                f"{self.lidar_topic}: stamps jumped ahead {ahead / NS_PER_S:.1f} s and stayed there: "
                "resynchronising")))
        return Verdict(Action.DROP, f"{self.lidar_topic}: cloud stamped {ahead / NS_PER_S:.1f} s ahead of "
                                    f"the LiDAR's clock (its previous clouds): dropped")

    def _behind_cloud(self, stamp_ns: int, monotonic_ns: int, last: int) -> Verdict:
        """Far behind the last accepted cloud: a restart when the previous cloud was too and this one follows
        on from it (two clouds agree on the new clock), else one bad stamp, dropped alone."""
        previous, self._behind = self._behind, (stamp_ns, monotonic_ns)
        follows = previous is not None and (
            abs((stamp_ns - previous[0]) - (monotonic_ns - previous[1])) <= self.tolerance_ns)
        if follows:
            return self._accept(stamp_ns, monotonic_ns, Verdict(Action.RESYNC, (
                f"{self.lidar_topic}: stamps jumped back {(last - stamp_ns) / NS_PER_S:.1f} s "
                "(bag loop or restart?): resynchronising")))
        return Verdict(Action.DROP, f"{self.lidar_topic}: cloud stamped {(last - stamp_ns) / NS_PER_S:.1f} s "
                                    "behind the LiDAR's clock (its previous clouds): dropped")

    def image(self, topic: str, shifted_stamp_ns: int, monotonic_ns: int) -> Verdict:
        """`shifted_stamp_ns`: the image's stamp with its camera's time offset added, as the sync sees it.
        Ahead is judged against the extrapolated clock (lenient while the LiDAR is silent or a bag plays
        slowly), behind against the last cloud (an image older than it by more cannot match any cloud)."""
        if self._last is None:
            return ACCEPT
        ahead = shifted_stamp_ns - self.reference(monotonic_ns)
        behind = self._last[0] - shifted_stamp_ns
        if ahead <= self.tolerance_ns and behind <= self.tolerance_ns:
            return ACCEPT
        off = f"{ahead / NS_PER_S:.1f} s ahead of" if ahead > 0 else f"{behind / NS_PER_S:.1f} s behind"
        return Verdict(Action.DROP, f"{topic}: stamps {off} the LiDAR's clock ({self.lidar_topic}): "
                                    "image dropped (camera clock not synchronised? "
                                    "set the camera's time_offset)")

    def _keeps_time(self, stamp_ns: int, monotonic_ns: int) -> bool:
        stamp, at = self._ahead[-1]
        return abs((stamp_ns - stamp) - (monotonic_ns - at)) <= self.tolerance_ns

    def _accept(self, stamp_ns: int, monotonic_ns: int, verdict: Verdict) -> Verdict:
        self._last = (stamp_ns, monotonic_ns)
        self._ahead.clear()
        self._behind = None
        return verdict
