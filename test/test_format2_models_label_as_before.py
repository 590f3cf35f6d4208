"""The input contract's defaults are the behaviour before it existed: models exported before it (metadata
format 2, no contract) label a frame as the code before the contract (commit a135180) did.

The two models in test/data are the synthetic models shipped until issue 16's retraining (format 2).
test/data/format2_reference_frame.npz holds one frame's inputs (points, the camera image, the rig YAML) and
the labels and confidence a135180's FusionPipeline and Engine gave them; test/data/make_format2_reference.py
is the recipe. The frame is stored, not regenerated: the simulator is deterministic on one machine but not
bit for bit across processors.

On the machine that made the file (2-core x86-64, AVX2, no AVX-512) today's code gives labels and
confidence bit identical to the stored ones (checked when the file was made). On another processor ONNX
Runtime's kernels (AVX2 vs AVX-512 blocking, FMA) round differently, so the test allows, and only allows:
- the set of labelled points: identical. It is geometry of the stored inputs (float64 projection and keep
  rules), not the network; a 1-ulp change moves a point across a pixel edge about once in 1e12 points.
- labels: a point's label may differ only where the top two classes nearly tie, which the stored
  confidence shows (a tie caps the top probability at 0.5), and on at most 0.1 % of the labelled points.
- confidence: within 1e-4 absolute where the label agrees. Measured: the other machine's frame and ORT
  against this one's moved confidences by at most 2.2e-6 and flipped no label; other ORT optimisation
  levels (other kernels) here by at most 1.3e-6.
  A real change fails it: intensities 1 % larger, or every image value + 1, moved confidences by 7e-2 to
  1e-1 and flipped 35 to 123 labels.
"""

from __future__ import annotations

import numpy as np
import pytest

from epmf_ros.core import engine as engine_module
from epmf_ros.core.engine import Engine
from epmf_ros.core.fusion import FusionPipeline

from .conftest import REPO
from .data.make_format2_reference import MODELS, reference_frame

DATA = REPO / "test" / "data"
REFERENCE = dict(np.load(DATA / "format2_reference_frame.npz"))

CONFIDENCE_ATOL = 1e-4  # ORT rounding across processors is ~1e-6; a 1 % input change is ~1e-1
TIE_CONFIDENCE = 0.5 + CONFIDENCE_ATOL  # a label can flip only where two classes tie: top <= 0.5
MAX_FLIPPED_FRACTION = 1e-3  # of the labelled points; 0 seen across the two machines measured


def label_frame(name: str) -> tuple[np.ndarray, np.ndarray]:
    rig, frame = reference_frame(REFERENCE)
    engine = Engine(DATA / f"format2_{name}.onnx", threads=1)
    assert engine.info.format == 2  # exported before the contract: every contract field takes its default
    seg = FusionPipeline(rig, engine)(frame)
    return seg.labels, seg.confidence


def assert_labels_as_before(name: str, labels: np.ndarray, confidence: np.ndarray) -> None:
    """The cross-processor comparison the module docstring states, one assertion per allowance."""
    ref_labels, ref_confidence = REFERENCE[f"{name}_labels"], REFERENCE[f"{name}_confidence"]
    labelled = ref_labels > 0
    assert labelled.sum() > 5000
    assert np.array_equal(labels > 0, labelled), "the labelled points changed: geometry, not rounding"
    flipped = labels != ref_labels
    assert flipped.sum() <= MAX_FLIPPED_FRACTION * labelled.sum(), f"{flipped.sum()} labels changed"
    assert np.all(ref_confidence[flipped] <= TIE_CONFIDENCE), "a label changed where no two classes tied"
    same = ~flipped
    np.testing.assert_allclose(confidence[same], ref_confidence[same], rtol=0, atol=CONFIDENCE_ATOL)


@pytest.mark.parametrize("name", MODELS)
def test_format2_model_labels_the_stored_frame_as_before_the_contract(name):
    labels, confidence = label_frame(name)
    assert_labels_as_before(name, labels, confidence)


@pytest.mark.parametrize("name", MODELS)
def test_the_tolerance_covers_other_kernels(monkeypatch, name):
    """Graph optimisation off runs other kernels (no conv + BN fusion, no NCHWc blocking): the rounding
    change a different processor brings, made on this one. The comparison must still hold."""
    import onnxruntime as ort

    plain_options = engine_module.session_options

    def unoptimised(threads: int = 0):
        options = plain_options(threads)
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        return options

    monkeypatch.setattr(engine_module, "session_options", unoptimised)
    labels, confidence = label_frame(name)
    assert_labels_as_before(name, labels, confidence)

