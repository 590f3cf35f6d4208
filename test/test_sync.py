"""The approximate-time synchroniser: matching, order, timeouts, bounded memory, determinism."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epmf_ros.base.system import NS_PER_S
from epmf_ros.core.sync import ApproximateSync

MS = 1_000_000


def run(sync, events):
    """events: (kind, camera, stamp_ns); returns every MatchedSet, the flush included."""
    out = []
    for kind, camera, stamp in events:
        if kind == "cloud":
            out += sync.add_cloud(stamp, f"cloud@{stamp}")
        else:
            out += sync.add_image(camera, stamp, stamp)
    return out + sync.flush()


def test_live_order_cloud_then_images():
    sync = ApproximateSync(["a", "b"], slop=0.05, camera_timeout=0.5)
    assert sync.add_cloud(100 * MS, "c") == []
    assert sync.add_image("a", 95 * MS, "a1") == []  # before t: a later image could be nearer
    assert sync.add_image("a", 110 * MS, "a2") == []  # a decided (a1 is nearer); b still waits
    (out,) = sync.add_image("b", 101 * MS, "b1")
    assert out.cloud == "c" and out.matches["a"].image == "a1" and out.matches["b"].image == "b1"
    assert not out.degraded


def test_image_outside_slop_is_missing():
    sync = ApproximateSync(["a"], slop=0.01)
    sync.add_image("a", 0, "a0")
    (out,) = sync.add_cloud(50 * MS, "c") + sync.add_image("a", 100 * MS, "a1")
    assert out.matches == {"a": None} and out.degraded and out.missing == ("a",)


def test_time_offset_shifts_image_stamps():
    sync = ApproximateSync(["a"], slop=0.01, time_offsets={"a": 0.04})
    sync.add_image("a", 60 * MS, "early")  # shifted to 100 ms
    sync.add_image("a", 100 * MS, "late")  # shifted to 140 ms
    (out,) = sync.add_cloud(100 * MS, "c")
    assert out.matches["a"].image == "early" and out.matches["a"].stamp_ns == 60 * MS


def test_silent_camera_does_not_hold_frames_back():
    sync = ApproximateSync(["a", "b"], slop=0.05, camera_timeout=0.3)
    sync.add_image("b", 0, "b0")
    for k in range(1, 4):
        sync.add_image("a", k * 100 * MS, f"a{k}")
    # b was last heard 0.4 s before the cloud: silent, so the cloud waits only the slop, not the timeout.
    assert sync.add_cloud(400 * MS, "c") + sync.add_image("a", 400 * MS, "a4") == []
    (out,) = sync.poll(450 * MS)
    assert out.matches["a"].image == "a4" and out.matches["b"] is None
    assert sync.stats.degraded == 1 and sync.stats.missing == {"a": 0, "b": 1}


def test_a_camera_coming_back_is_matched_though_its_image_arrives_after_the_cloud():
    sync = ApproximateSync(["a", "b"], slop=0.05, camera_timeout=0.3)
    sync.add_image("a", 0, "a0")
    sync.add_image("b", 0, "b0")
    # Both cameras silent for 1 s; then the cloud comes in just before its images.
    assert sync.add_cloud(1000 * MS, "c") == []
    assert sync.add_image("a", 1005 * MS, "a1") == []
    (out,) = sync.add_image("b", 1004 * MS, "b1")
    assert out.matches["a"].image == "a1" and out.matches["b"].image == "b1" and not out.degraded


def test_poll_releases_after_camera_timeout():
    sync = ApproximateSync(["a"], camera_timeout=0.5)
    sync.add_image("a", 0, "a0")
    assert sync.add_cloud(20 * MS, "c") == []
    assert sync.poll(400 * MS) == []
    (out,) = sync.poll(520 * MS)
    assert out.matches["a"].image == "a0"  # within slop, the best there was


def test_camera_info_is_latched_latest_wins():
    sync = ApproximateSync(["a"])
    sync.add_info("a", "info1")
    sync.add_info("a", "info2")
    (out,) = sync.add_image("a", 0, "img") + sync.add_cloud(0, "c")
    assert out.infos == {"a": "info2"} and out.matches["a"].info == "info2"


def test_late_cloud_dropped_and_overflow_emits_oldest():
    sync = ApproximateSync(["a"], queue_size=2, camera_timeout=10.0)
    assert sync.add_cloud(100, "c1") == [] and sync.add_cloud(200, "c2") == []
    (forced,) = sync.add_cloud(300, "c3")
    assert forced.cloud == "c1" and forced.matches == {"a": None}
    assert sync.stats.clouds_dropped_overflow == 1
    sync.add_image("a", 1000, "img")
    sync.flush()
    assert sync.add_cloud(250, "old") == [] and sync.stats.clouds_dropped_late == 1


def test_unknown_camera_and_offset_rejected():
    with pytest.raises(ValueError):
        ApproximateSync(["a"], time_offsets={"b": 0.1})
    with pytest.raises(ValueError):
        ApproximateSync(["a"]).add_image("b", 0, None)


stamps = st.integers(min_value=0, max_value=2 * NS_PER_S)
events = st.lists(
    st.tuples(st.sampled_from(["cloud", "image"]), st.sampled_from(["a", "b"]), stamps), max_size=80
)


@settings(max_examples=200, deadline=None)
@given(events, st.integers(1, 6), st.sampled_from([0.0, 0.01, 0.05, 0.2]), st.sampled_from([0.0, 0.1, 0.5]))
def test_properties_any_interleaving(evs, queue, slop, timeout):
    sync = ApproximateSync(["a", "b"], queue_size=queue, slop=slop, camera_timeout=timeout)
    out = []
    for kind, camera, stamp in evs:
        out += sync.add_cloud(stamp, f"cloud@{stamp}") if kind == "cloud" else sync.add_image(camera, stamp, stamp)
        # Bounded memory, whatever arrives.
        assert sync.pending <= queue
        assert all(len(state.stamps) <= queue for state in sync._cameras.values())
    out += sync.flush()
    emitted = [m.stamp_ns for m in out]
    assert emitted == sorted(set(emitted))  # stamp order, each cloud at most once
    clouds = [s for k, _, s in evs if k == "cloud"]
    assert len(emitted) + sync.stats.clouds_dropped_late == len(clouds)
    for m in out:
        for match in m.matches.values():
            assert match is None or abs(match.stamp_ns - m.stamp_ns) <= round(slop * NS_PER_S)
    # Determinism: the same input gives the same output.
    again = ApproximateSync(["a", "b"], queue_size=queue, slop=slop, camera_timeout=timeout)
    assert [(m.stamp_ns, m.matches) for m in run(again, evs)] == [(m.stamp_ns, m.matches) for m in out]


@settings(max_examples=200, deadline=None)
@given(st.lists(stamps, max_size=10), st.lists(stamps, max_size=10, unique=True), st.sampled_from([0.01, 0.1]))
def test_images_first_matches_brute_force_nearest(image_stamps, cloud_stamps, slop):
    sync = ApproximateSync(["a"], queue_size=32, slop=slop, camera_timeout=100.0)
    out = run(sync, [("image", "a", s) for s in image_stamps] + [("cloud", "", s) for s in sorted(cloud_stamps)])
    assert [m.stamp_ns for m in out] == sorted(cloud_stamps)
    for m in out:
        near = sorted(image_stamps, key=lambda s: (abs(s - m.stamp_ns), s))
        expected = near[0] if near and abs(near[0] - m.stamp_ns) <= round(slop * NS_PER_S) else None
        assert (m.matches["a"].stamp_ns if m.matches["a"] else None) == expected


def test_reset_after_time_jumps_back_keeps_stats_and_info():
    sync = ApproximateSync(["a"], camera_timeout=0.1)
    sync.add_info("a", "info")
    sync.add_image("a", 10 * NS_PER_S, "late")
    assert len(sync.add_cloud(10 * NS_PER_S, "c")) == 1
    sync.reset()
    (out,) = sync.add_image("a", 0, "img") + sync.add_cloud(0, "again")
    assert out.matches["a"].image == "img" and out.infos == {"a": "info"} and sync.stats.emitted == 2


def test_retune_moves_queued_images_with_a_new_offset_and_widens_the_slop():
    """A live `ros2 param set` of a camera's time_offset or the slop: the next cloud matches by the new values,
    the images already queued included."""
    sync = ApproximateSync(["a"], slop=0.01, camera_timeout=0.5)
    sync.add_image("a", 60 * MS, "late camera")  # stamped 60 ms after the sweep it belongs to
    sync.retune(slop=0.01, camera_timeout=0.5, time_offsets={"a": -0.06})
    (out,) = sync.add_cloud(0, "c") + sync.add_image("a", 160 * MS, "next")
    assert out.matches["a"].image == "late camera"
    sync.retune(slop=0.2, camera_timeout=0.5, time_offsets={"a": 0.0})
    (out,) = sync.add_cloud(300 * MS, "c2") + sync.add_image("a", 600 * MS, "far")
    assert out.matches["a"].image == "next"  # 140 ms off: outside the old slop, inside the new one
    with pytest.raises(ValueError, match="unknown cameras: b"):
        sync.retune(slop=0.01, camera_timeout=0.5, time_offsets={"b": 0.0})
