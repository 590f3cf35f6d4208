"""StampGuard: stamps from clocks that are off are named and kept away from the synchroniser."""

from epmf_ros.core.stamp_guard import Action, StampGuard

S = 1_000_000_000
MS = 1_000_000


def test_an_image_from_a_clock_ten_seconds_ahead_is_dropped_and_named():
    guard = StampGuard("/points")
    assert guard.cloud(100 * S, 0).action is Action.ACCEPT
    assert guard.image("/front/image", 100 * S + 5 * MS, 1 * MS).action is Action.ACCEPT
    verdict = guard.image("/left/image", 110 * S + 5 * MS, 1 * MS)
    assert verdict.action is Action.DROP and verdict.reason.startswith("/left/image: stamps 10.0 s ahead of")
    assert "behind" in guard.image("/left/image", 90 * S, 1 * MS).reason


def test_the_lidar_clock_runs_on_between_clouds():
    guard = StampGuard("/points")
    guard.cloud(100 * S, 0)
    # 3 s later by the wall clock, an image stamped 3 s after the last cloud is on time
    assert guard.image("/front/image", 103 * S, 3 * S).action is Action.ACCEPT


def test_one_far_future_cloud_is_dropped_and_the_next_valid_one_accepted():
    guard = StampGuard("/points")
    guard.cloud(100 * S, 0)
    verdict = guard.cloud(200 * S, 100 * MS)
    assert verdict.action is Action.DROP and "99.9 s ahead" in verdict.reason
    assert guard.cloud(100 * S + 200 * MS, 200 * MS).action is Action.ACCEPT


def test_a_clock_that_jumps_ahead_and_stays_becomes_the_new_time_base():
    guard = StampGuard("/points", confirm=3)
    guard.cloud(100 * S, 0)
    actions = [guard.cloud(200 * S + k * 100 * MS, (k + 1) * 100 * MS).action for k in range(3)]
    assert actions == [Action.DROP, Action.DROP, Action.RESYNC]
    assert guard.image("/front/image", 200 * S + 205 * MS, 300 * MS).action is Action.ACCEPT


def test_time_going_back_and_running_on_from_there_is_a_restart():
    """A bag loop: the first cloud back in time is dropped, the next that keeps time with it confirms it."""
    guard = StampGuard("/points")
    guard.cloud(100 * S, 0)
    assert guard.cloud(10 * S, 100 * MS).action is Action.DROP
    verdict = guard.cloud(10 * S + 100 * MS, 200 * MS)
    assert verdict.action is Action.RESYNC and "jumped back 89.9 s" in verdict.reason
    assert guard.image("/front/image", 10 * S + 105 * MS, 200 * MS).action is Action.ACCEPT


def test_one_cloud_stamped_zero_costs_that_cloud_alone():
    """A driver's one unset stamp must not become the LiDAR's time base (the next clouds would all look
    100 s ahead and be dropped until three confirmed the 'jump')."""
    guard = StampGuard("/points")
    guard.cloud(100 * S, 0)
    verdict = guard.cloud(0, 100 * MS)
    assert verdict.action is Action.DROP and "100.0 s behind" in verdict.reason
    actions = [guard.cloud(100 * S + k * 100 * MS, k * 100 * MS).action for k in range(2, 6)]
    assert actions == [Action.ACCEPT] * 4
    assert guard.image("/front/image", 100 * S + 505 * MS, 500 * MS).action is Action.ACCEPT
