"""The scene generator's rare-class knobs: each moves its classes' shares the asked way, the default streets
stay as they were, and the same seed and settings give the same scenes."""

from dataclasses import replace

import numpy as np
import pytest

from epmf_ros.base.errors import InputError
from epmf_ros.core.labels import CLASS_NAMES, RAW_ID
from epmf_ros.core.rig import load_rig
from epmf_ros.sim.cli import placement_from_args
from epmf_ros.sim.lidar import HDL64E
from epmf_ros.sim.scene import Placement, generate_scene
from epmf_ros.sim.simulate import Simulator
from epmf_ros.sim.stats import set_statistics

from .conftest import CONFIG

SCENES = 12


def _faces_per_class(placement: Placement, seed: int = 0) -> dict[str, int]:
    """Faces of each raw class over SCENES streets (each thing has a fixed face count: faces count things)."""
    raw = np.concatenate([generate_scene(np.random.default_rng([seed, k, 0]), placement=placement).face_label
                          for k in range(SCENES)]) & 0xFFFF
    return {name: int((raw == RAW_ID[name]).sum()) for name in
            ("bicycle", "motorcycle", "person", "bicyclist", "motorcyclist", "pole", "traffic-sign", "fence",
             "car")}


@pytest.fixture(scope="module")
def default_faces():
    return _faces_per_class(Placement())


def test_default_placement_leaves_the_streets_unchanged():
    for k in range(3):
        a = generate_scene(np.random.default_rng([4, k, 0]), 20.0, 8.0)
        b = generate_scene(np.random.default_rng([4, k, 0]), 20.0, 8.0, Placement.rare(1.0))
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.face_label, b.face_label)
        assert a.lighting.name == b.lighting.name


@pytest.mark.parametrize("knob, classes", [
    ("riders", ("bicyclist", "motorcyclist")),
    ("two_wheelers", ("bicycle", "motorcycle")),
    ("pedestrians", ("person",)),
    ("signs", ("traffic-sign",)),
    ("poles", ("pole",)),
    ("fences", ("fence",)),
])
def test_each_knob_raises_its_classes_and_zero_removes_them(default_faces, knob, classes):
    more = _faces_per_class(replace(Placement(), **{knob: 4.0}))
    for name in classes:
        assert more[name] > 1.5 * max(default_faces[name], 1), (knob, name, default_faces[name], more[name])
    if knob in ("riders", "pedestrians"):
        none = _faces_per_class(replace(Placement(), **{knob: 0.0}))
        assert all(none[name] == 0 for name in classes), (knob, none)


def test_riders_on_motorcycles(default_faces):
    kerb = _faces_per_class(replace(Placement(), kerb_motor_share=1.0))
    assert kerb["motorcyclist"] > 1.5 * max(default_faces["motorcyclist"], 1)
    assert kerb["bicyclist"] < default_faces["bicyclist"]
    assert _faces_per_class(replace(Placement(), motor_share=0.0))["motorcyclist"] == 0


def test_groups_of_pedestrians():
    alone = _faces_per_class(replace(Placement(), group_chance=0.0))["person"]
    crowds = _faces_per_class(replace(Placement(), group_chance=1.0, group_size_max=6))["person"]
    assert crowds > 2 * alone


def test_rare_knobs_raise_the_point_shares_in_view_deterministically():
    # Four frames of the synthetic rig with a lighter LiDAR (512 steps a turn): the LiDAR returns in the
    # camera's view, as `epmf sim stats` counts them.
    rig = load_rig(CONFIG / "synthetic.yaml")
    lidar = replace(HDL64E, azimuth_steps=512)

    def shares(placement):
        stats = set_statistics(Simulator(rig, seed=5, lidar=lidar, placement=placement), range(4), progress=False)
        return stats["counts_view"] / stats["counts_view"].sum(), stats

    base, _ = shares(Placement())
    rare, stats = shares(Placement.rare(4.0))
    again, stats_again = shares(Placement.rare(4.0))
    assert np.array_equal(stats["counts_view"], stats_again["counts_view"])  # same seed, same result
    assert np.array_equal(stats["counts_bins"], stats_again["counts_bins"])
    index = {name: k for k, name in enumerate(CLASS_NAMES)}
    rare_classes = ["bicycle", "motorcycle", "person", "bicyclist", "motorcyclist", "pole", "traffic-sign", "fence"]
    assert sum(rare[index[n]] for n in rare_classes) > 1.5 * sum(base[index[n]] for n in rare_classes)
    for name in ("person", "pole", "traffic-sign", "fence"):
        assert rare[index[name]] > base[index[name]], name


def test_placement_options_are_checked():
    assert placement_from_args(1.0, []) == Placement()
    got = placement_from_args(2.0, ["riders=5", "group_size_max=4"])
    assert got.riders == 5.0 and got.signs == 2.0 and got.group_size_max == 4
    for bad in (["riders"], ["wheels=2"], ["riders=many"], ["riders=-1"], ["poles=0"]):
        with pytest.raises(InputError):
            placement_from_args(1.0, bad)
    with pytest.raises(InputError, match="riders"):
        placement_from_args(20.0, [])


def test_worker_processes_use_the_same_placement(tmp_path):
    from . import sim_helpers as sh

    rig = load_rig(sh.write_scaled_rig(tmp_path / "rig.yaml", 0.25))
    lidar = replace(HDL64E, azimuth_steps=256)
    sim = Simulator(rig, seed=2, lidar=lidar, placement=Placement.rare(5.0))
    alone = [f.scan.labels for f in sim.frames(range(2))]
    pooled = [f.scan.labels for f in sim.frames(range(2), workers=2)]
    default = [f.scan.labels for f in Simulator(rig, seed=2, lidar=lidar).frames(range(2))]
    assert all(np.array_equal(a, b) for a, b in zip(alone, pooled, strict=True))
    assert not all(np.array_equal(a, b) for a, b in zip(alone, default, strict=True))


def test_the_dataset_records_a_placement_that_is_not_the_default(tmp_path):
    import json

    from epmf_ros.sim.dataset import write_dataset

    from . import sim_helpers as sh

    rig = load_rig(sh.write_scaled_rig(tmp_path / "rig.yaml", 0.25))
    lidar = replace(HDL64E, azimuth_steps=256)
    for name, placement in (("rare", Placement.rare(3.0)), ("default", Placement())):
        write_dataset(tmp_path / name, Simulator(rig, seed=2, lidar=lidar, placement=placement), range(1),
                      progress=False)
    rare = json.loads((tmp_path / "rare" / "sequences" / "00" / "sim.json").read_text())
    assert rare["placement"]["riders"] == 3.0 and rare["placement"]["kerb_motor_share"] == 0.5
    assert "placement" not in json.loads((tmp_path / "default" / "sequences" / "00" / "sim.json").read_text())
