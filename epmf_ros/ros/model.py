"""The model a configured node runs: the engine, warmed up for the rig's camera shapes, and its pipeline.

Loaded at configure, with what the ROS log must say about it: the provider choice, a fallback's warning,
the variable-canvas note, and a model made for another rig; and the class filter of `~/filtered`, its class
names resolved against the model's classes (unknown names refused at configure, with the nearest one).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from epmf_ros.core.class_filter import ClassFilter, make_class_filter
from epmf_ros.core.fusion import FusionPipeline
from epmf_ros.core.plausibility import model_rig_warnings
from epmf_ros.core.rig import Rig

if TYPE_CHECKING:
    from epmf_ros.core.engine import Engine


def load_model(rig: Rig, logger: Any) -> tuple[Engine, FusionPipeline]:
    """The rig's model as an Engine and a FusionPipeline over it; raises InputError (one line) for a model
    that cannot run this rig. The engine runs every camera's input shape once here, so that TensorRT builds
    before the first frame."""
    from epmf_ros.core.engine import Engine
    from epmf_ros.core.warmup import rig_input_shapes

    # The model's class set (ids, names, palette) is the node's; a rig that names classes must agree.
    engine = Engine(rig.model_path, rig.providers, rig.threads,
                    expected_classes=len(rig.classes) if rig.classes_given else None,
                    provider_options=rig.provider_options, require_providers=rig.require_providers,
                    prepare=rig.prepare, logger=logger, input_shapes=rig_input_shapes(rig, logger),
                    warmup=True)  # every camera shape run once here: TensorRT builds before the first frame
    pipeline = FusionPipeline(rig, engine)
    for line in model_rig_warnings(rig, engine.info):  # a model made for another rig: say so at configure
        logger.warning(line)
    return engine, pipeline


def class_filter(rig: Rig, classes: tuple[str, ...]) -> ClassFilter | None:
    """The filter of `~/filtered` over the model's `classes`; None when the rig asks for no filtered cloud.
    Raises InputError naming the rig and the key for a class the model does not have."""
    filtered = rig.filtered
    return make_class_filter(classes, filtered.keep_classes, filtered.drop_classes, filtered.keep_unseen,
                             rig.source)
