"""How test/data/format2_reference_frame.npz was made: the recipe, runnable again.

The file holds one frame's pipeline INPUTS (points, the camera image, the rig YAML that gives calibration
and crop rules) and the labels and confidence that the code before the input contract (commit a135180,
before issue 13) gave the two format-2 models in test/data on exactly those inputs. The test then needs no
simulator: the simulator is deterministic on one machine but not bit for bit across processors.

Made in two steps, on a 2-core x86-64 with AVX2 and no AVX-512 (onnxruntime 1.32.0 CPU, numpy 2.4.6 with
OpenBLAS 0.3.31):

1. The inputs, with the code of branch issue22 at a41edea (config/synthetic.yaml at scale 1.0 without its model path,
   simulator seed 11, frame 0, HDL-64E with 1024 azimuth steps)::

       cd REPO && PYTHONPATH=REPO python test/data/make_format2_reference.py inputs /tmp/inputs.npz

2. The labels, with the code of commit a135180 (a throw-away worktree, removed afterwards)::

       git worktree add --detach /tmp/old_a135180 a135180
       cd /tmp && PYTHONPATH=/tmp/old_a135180 python REPO/test/data/make_format2_reference.py \\
           labels /tmp/inputs.npz REPO/test/data REPO/test/data/format2_reference_frame.npz
       git worktree remove /tmp/old_a135180

Step 2 uses only what both trees have (load_rig, Camera.view, Frame, Engine, FusionPipeline), so it runs
on either (before issue 23 those modules sat at the top of epmf_ros/, since then in epmf_ros/core/); it
prints which tree's `epmf_ros` it labelled with.
"""

from __future__ import annotations

import importlib
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

MODELS = ("epmf_synthetic", "lidar_only_synthetic")
CAMERA = "image_2"


def core(module: str):
    """A pipeline module of whichever tree is on the path: epmf_ros/core/ now, epmf_ros/ at a135180."""
    try:
        return importlib.import_module(f"epmf_ros.core.{module}")
    except ModuleNotFoundError:
        return importlib.import_module(f"epmf_ros.{module}")


def make_inputs(out: Path) -> None:
    """The simulator frame of the original test, saved as plain arrays and the rig's YAML text."""
    from epmf_ros.core.rig import load_rig
    from epmf_ros.sim.lidar import HDL64E
    from epmf_ros.sim.simulate import Simulator
    from test.sim_helpers import write_scaled_rig

    with tempfile.TemporaryDirectory() as folder:
        rig_path = write_scaled_rig(Path(folder) / "rig.yaml", 1.0)
        rig_yaml = rig_path.read_text()
        rig = load_rig(rig_path)
    frame = Simulator(rig, seed=11, lidar=replace(HDL64E, azimuth_steps=1024)).frame(0).to_frame(rig)
    assert tuple(frame.views) == (CAMERA,), frame.views.keys()
    np.savez_compressed(out, points=frame.points, image=frame.views[CAMERA].image, rig_yaml=np.array(rig_yaml))


def make_labels(inputs: Path, models: Path, out: Path) -> None:
    """Label the saved inputs with whichever epmf_ros is on the path (a135180's for the reference)."""
    import epmf_ros

    Engine, FusionPipeline = core("engine").Engine, core("fusion").FusionPipeline

    print(f"labelling with {Path(epmf_ros.__file__).parent}")
    saved = dict(np.load(inputs))
    rig, frame = reference_frame(saved)
    for name in MODELS:
        seg = FusionPipeline(rig, Engine(models / f"format2_{name}.onnx", threads=1))(frame)
        saved[f"{name}_labels"], saved[f"{name}_confidence"] = seg.labels, seg.confidence
        print(f"{name}: {(seg.labels > 0).sum()} of {len(seg.labels)} points labelled")
    np.savez_compressed(out, **saved)


def reference_frame(saved: dict[str, np.ndarray]):
    """(rig, Frame) from the saved inputs; shared with the test so both build the frame the same way."""
    Frame, load_rig = core("frame").Frame, core("rig").load_rig
    with tempfile.TemporaryDirectory() as folder:
        rig_path = Path(folder) / "rig.yaml"
        rig_path.write_text(str(saved["rig_yaml"]))
        rig = load_rig(rig_path)
    view = rig.camera(CAMERA).view(np.ascontiguousarray(saved["image"]))
    return rig, Frame(points=np.ascontiguousarray(saved["points"]), views={CAMERA: view})


def main(argv: list[str]) -> None:
    if argv[:1] == ["inputs"] and len(argv) == 2:
        make_inputs(Path(argv[1]))
    elif argv[:1] == ["labels"] and len(argv) == 4:
        make_labels(Path(argv[1]), Path(argv[2]), Path(argv[3]))
    else:
        sys.exit("usage: make_format2_reference.py inputs OUT.npz | labels INPUTS.npz MODELS_DIR OUT.npz")


if __name__ == "__main__":
    main(sys.argv[1:])
