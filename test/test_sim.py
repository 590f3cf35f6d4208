"""The simulator: determinism, LiDAR/camera label consistency, beam models, scene content."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.geometry import Intrinsics, project_points
from epmf_ros.core.labels import RAW_ID, to_training_ids
from epmf_ros.core.rig import Rig, load_rig
from epmf_ros.sim.lidar import HDL32E, HDL64E, beam_model
from epmf_ros.sim.scene import generate_scene
from epmf_ros.sim.simulate import Simulator

from .conftest import CONFIG


def small_rig(scale: float = 0.25) -> Rig:
    """config/synthetic.yaml with its camera scaled down (same field of view), to keep tests fast."""
    rig = load_rig(CONFIG / "synthetic.yaml")
    camera = rig.cameras[0]
    intr = camera.intrinsics
    S = np.diag([scale, scale, 1.0])
    small = Intrinsics(width=round(intr.width * scale), height=round(intr.height * scale), K=S @ intr.K,
                       P=S @ intr.P, R=intr.R, D=intr.D, distortion_model=intr.distortion_model)
    return replace(rig, cameras=(replace(camera, intrinsics=small),))


SMALL_LIDAR = replace(HDL64E, azimuth_steps=1024)


def test_same_seed_same_bytes_and_other_seed_differs():
    a = Simulator(small_rig(), seed=7, lidar=SMALL_LIDAR).frame(3)
    b = Simulator(small_rig(), seed=7, lidar=SMALL_LIDAR).frame(3)
    c = Simulator(small_rig(), seed=8, lidar=SMALL_LIDAR).frame(3)
    assert a.scan.points.tobytes() == b.scan.points.tobytes()
    assert a.scan.labels.tobytes() == b.scan.labels.tobytes()
    assert a.scan.ring.tobytes() == b.scan.ring.tobytes()
    assert a.cameras["image_2"].image.tobytes() == b.cameras["image_2"].image.tobytes()
    assert a.stamp_ns == b.stamp_ns
    assert a.scan.points.shape != c.scan.points.shape or not np.array_equal(a.scan.points, c.scan.points)


def test_frames_do_not_depend_on_what_was_made_before():
    sim = Simulator(small_rig(), seed=2, lidar=SMALL_LIDAR, frames_per_scene=3)
    sim.frame(0)
    late = sim.frame(4)
    fresh = Simulator(small_rig(), seed=2, lidar=SMALL_LIDAR, frames_per_scene=3).frame(4)
    assert late.scan.points.tobytes() == fresh.scan.points.tobytes()
    assert late.cameras["image_2"].image.tobytes() == fresh.cameras["image_2"].image.tobytes()


@pytest.mark.parametrize("seed, frames_per_scene, index, scale", [(0, 1, 0, 0.5), (1, 1, 0, 0.5), (2, 5, 3, 0.5),
                                                                   (3, 1, 0, 1.0)])
def test_lidar_label_matches_the_rendered_label_where_the_camera_sees_the_return(seed, frames_per_scene, index, scale):
    rig = small_rig(scale)
    camera = rig.cameras[0]
    # the instantaneous sweep: the camera sees the scene from where every point was cast
    frame = Simulator(rig, seed=seed, lidar=SMALL_LIDAR, frames_per_scene=frames_per_scene,
                      instant_sweep=True).frame(index)
    render = frame.cameras[camera.name]
    proj = project_points(frame.scan.points[:, :3], camera.T_cam_lidar, camera.intrinsics)
    h, w = render.labels.shape
    inside = np.flatnonzero(proj.in_front & (proj.u >= 0) & (proj.u < w) & (proj.v >= 0) & (proj.v < h))
    rows, cols = np.floor(proj.v[inside]).astype(int), np.floor(proj.u[inside]).astype(int)
    # Unoccluded: the surface the camera sees at that pixel is as far as the return (range noise is 2 cm).
    seen = np.abs(render.depth[rows, cols] - proj.depth[inside]) < 0.1 + 0.01 * proj.depth[inside]
    assert len(inside) > 1000 and seen.mean() > 0.8
    agree = (render.labels[rows, cols][seen] & 0xFFFF) == (frame.scan.labels[inside][seen] & 0xFFFF)
    assert agree.mean() >= 0.98, agree.mean()


def test_traffic_moves_within_a_scene_and_the_street_does_not():
    sim = Simulator(small_rig(), seed=6, lidar=SMALL_LIDAR, frames_per_scene=10)
    scene = sim.scene(0)[0]
    moving = np.linalg.norm(scene.velocities[scene.faces[:, 0]], axis=1) > 0
    assert moving.any() and not moving.all()
    moving_labels = set((np.unique(scene.face_label[moving]) & 0xFFFF).tolist())
    assert moving_labels <= {RAW_ID[k] for k in ("car", "truck", "other-vehicle", "bicycle", "motorcycle",
                                                 "bicyclist", "motorcyclist")}
    a, b = sim.pose(0), sim.pose(9)
    assert b[0, 3] - a[0, 3] == pytest.approx(sim.speed * 0.9)


def test_beam_models_and_scan_layout():
    assert HDL64E.beams == 64 and HDL64E.elevations_deg[0] == pytest.approx(2.0)
    assert HDL64E.elevations_deg[-1] == pytest.approx(-24.9)
    assert HDL32E.beams == 32 and HDL32E.elevations_deg[0] == pytest.approx(10.67)
    assert HDL32E.elevations_deg[-1] == pytest.approx(-30.67)
    frame = Simulator(small_rig(), seed=1, lidar=replace(HDL32E, azimuth_steps=512)).frame(0)
    pts, ring = frame.scan.points, frame.scan.ring
    assert pts.dtype == np.float32 and pts.shape[1] == 4 and ring.dtype == np.uint16
    assert ring.max() < 32 and np.all(np.diff(ring.astype(int)) >= 0)  # ring-major order
    rng = np.linalg.norm(pts[:, :3], axis=1)
    assert rng.min() >= HDL32E.min_range - 0.1 and rng.max() <= HDL32E.max_range + 0.1
    assert 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
    elevation = np.degrees(np.arcsin(pts[:, 2] / rng))
    expected = np.asarray(HDL32E.elevations_deg)[ring]
    assert np.abs(elevation - expected).max() < 0.01
    with pytest.raises(InputError):
        beam_model("vlp7")
    with pytest.raises(InputError):
        beam_model("hdl64e", azimuth_steps=2)


def test_returns_thin_out_with_distance():
    frame = Simulator(small_rig(), seed=4, lidar=SMALL_LIDAR).frame(0)
    d = np.linalg.norm(frame.scan.points[:, :2], axis=1)
    near = np.count_nonzero((d > 5) & (d < 10)) / (np.pi * (10 ** 2 - 5 ** 2))
    far = np.count_nonzero((d > 40) & (d < 45)) / (np.pi * (45 ** 2 - 40 ** 2))
    assert near > 10 * far


def test_scenes_hold_the_classes_at_sensible_sizes():
    present = set()
    for k in range(12):
        scene = generate_scene(np.random.default_rng([5, k, 0]))
        assert 1500 < len(scene.faces) < 20000
        present |= set(np.unique(to_training_ids(scene.face_label)).tolist())
    assert len(present - {0}) >= 18  # every training class but perhaps the rarest


def test_intensity_sees_paint_and_material():
    frame = Simulator(small_rig(), seed=3, lidar=SMALL_LIDAR).frame(0)
    raw = frame.scan.labels & 0xFFFF
    r = frame.scan.points[:, 3]
    road = r[raw == RAW_ID["road"]]
    assert np.percentile(road, 99) > 2 * np.median(road)  # lane markings are retro-reflective
    veg = r[raw == RAW_ID["vegetation"]]
    assert np.median(veg) > np.median(road)
