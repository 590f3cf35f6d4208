"""The class filter of the node's `~/filtered` cloud: class names to class indices, and the points to keep.

Names are the model's class set's (index 0 is `unlabelled`, a class like any other here); a rig names the
classes to keep (`output.filtered.keep_classes`) or the classes to drop (`output.filtered.drop_classes`),
never both. A point no camera saw has label 0 without the network having said so: whether it goes into
the filtered cloud is its own key (`output.filtered.keep_unseen`), not its label's.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from epmf_ros.base.errors import InputError

KEEP, DROP = "output.filtered.keep_classes", "output.filtered.drop_classes"


def class_indices(names: Sequence[str], classes: Sequence[str], key: str) -> np.ndarray:
    """The indices of `names` in `classes`, in the order given; an unknown name raises InputError with the
    nearest known one (`output.filtered.keep_classes: unknown class 'cars' (did you mean 'car'?)`)."""
    index = {name: k for k, name in enumerate(classes)}
    for name in names:
        if name not in index:
            near = difflib.get_close_matches(name, list(classes), n=1, cutoff=0.5)
            hint = f"did you mean {near[0]!r}?" if near else f"the model's classes: {', '.join(classes)}"
            raise InputError(f"{key}: unknown class {name!r} ({hint})")
    return np.array([index[name] for name in names], dtype=np.int64)


@dataclass(frozen=True)
class ClassFilter:
    """Which labels pass (one bool per class index) and whether the points no camera saw pass."""

    passes: np.ndarray  # bool, one per class of the model
    keep_unseen: bool = False

    def mask(self, labels: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """N bool: the points of the filtered cloud. labels: N class indices; seen: N bool, some camera
        labelled the point. A label beyond the class set (none the engine gives) does not pass."""
        labels = np.asarray(labels)
        in_set = labels < len(self.passes)
        passes = np.zeros(len(labels), bool)
        passes[in_set] = self.passes[labels[in_set]]
        return np.where(seen, passes, self.keep_unseen)


def make_class_filter(classes: Sequence[str], keep: Sequence[str] | None, drop: Sequence[str] | None,
                      keep_unseen: bool = False, source: str = "<parameters>") -> ClassFilter | None:
    """The filter the rig's keys describe over the model's `classes`; None when neither list is given.
    Raises InputError (naming `source` and the key) for both lists given, or an unknown class name."""
    if keep is None and drop is None:
        return None
    if keep is not None and drop is not None:
        raise InputError(f"{source}: {KEEP} and {DROP}: give one of them, not both")
    key, names = (KEEP, keep) if keep is not None else (DROP, drop)
    try:
        chosen = class_indices(names, classes, key)
    except InputError as error:
        raise InputError(f"{source}: {error}") from None
    passes = np.zeros(len(classes), bool)
    passes[chosen] = True
    return ClassFilter(passes if keep is not None else ~passes, keep_unseen)
