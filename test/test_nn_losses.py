"""The training losses (Sec. 3.3-3.4) against hand-computed values and their limits."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from epmf_ros.nn.losses import (
    EPMFLoss,
    LossSettings,
    class_weights,
    confidence,
    focal_loss,
    lovasz_softmax,
    perception_aware_loss,
)


def _random_batch(seed=0, classes=5, shape=(2, 6, 7)):
    gen = torch.Generator().manual_seed(seed)
    logits = torch.randn((shape[0], classes, *shape[1:]), generator=gen) * 2
    target = torch.randint(0, classes, shape, generator=gen)
    return logits, target


def test_focal_with_exponent_zero_is_weighted_cross_entropy_over_labelled_pixels():
    logits, target = _random_batch()
    alpha = torch.tensor([0.0, 0.5, 1.0, 2.0, 3.0])
    ce = F.cross_entropy(logits, target, weight=alpha, reduction="none")  # 0 where label 0 (weight 0)
    expected = ce.sum() / (target != 0).sum()  # Eq. (11): 1/K, K = labelled pixels
    assert torch.allclose(focal_loss(logits, target, alpha, gamma=0.0), expected, atol=1e-6)


def test_focal_hand_computed():
    # One labelled pixel of class 1 with p = 0.8 and one of class 2 with p = 0.25, one unlabelled pixel.
    probs = torch.tensor([[0.1, 0.8, 0.1], [0.25, 0.5, 0.25], [0.2, 0.5, 0.3]])
    logits = probs.log()[None].permute(0, 2, 1)[..., None]  # (1, 3, 3, 1)
    target = torch.tensor([[[1], [2], [0]]])
    fl = lambda p: -((1 - p) ** 2) * math.log(p)  # noqa: E731
    assert focal_loss(logits, target).item() == pytest.approx((fl(0.8) + fl(0.25)) / 2, rel=1e-5)
    alpha = torch.tensor([0.0, 2.0, 4.0])
    assert focal_loss(logits, target, alpha).item() == pytest.approx((2 * fl(0.8) + 4 * fl(0.25)) / 2, rel=1e-5)


def test_focal_ignores_unlabelled_pixels_entirely():
    logits, target = _random_batch()
    changed = logits.clone()
    changed[:, :, target[0] == 0] = 100.0  # only pixels whose label is 0 in image 0
    assert torch.allclose(focal_loss(logits[:1], target[:1]), focal_loss(changed[:1], target[:1]))
    assert focal_loss(logits, torch.zeros_like(target)).item() == 0.0


def test_lovasz_of_a_perfect_prediction_is_zero():
    _, target = _random_batch()
    perfect = F.one_hot(target, 5).permute(0, 3, 1, 2).float()
    assert lovasz_softmax(perfect, target).item() == pytest.approx(0.0, abs=1e-7)


def test_lovasz_hand_computed():
    # Pixel A, class 1: O = (0, .8, .2); pixel B, class 2: O = (0, .4, .6).
    # Class 1: errors sorted (B .4 not fg, A .2 fg): Jaccard steps 0.5, 0.5 -> 0.3.
    # Class 2: errors sorted (B .4 fg, A .2 not fg): steps 1, 0 -> 0.4. Mean 0.35.
    probs = torch.tensor([[0.0, 0.8, 0.2], [0.0, 0.4, 0.6]]).T[None, :, :, None]  # (1, 3, 2, 1)
    target = torch.tensor([[[1], [2]]])
    assert lovasz_softmax(probs, target).item() == pytest.approx(0.35, abs=1e-6)


def test_lovasz_of_hard_predictions_is_one_minus_iou():
    # At 0/1 errors the Lovasz extension equals the Jaccard loss itself.
    logits, target = _random_batch(seed=3)
    predicted = logits.argmax(1)
    hard = F.one_hot(predicted, 5).permute(0, 3, 1, 2).float()
    keep = target != 0
    ious = []
    for s in target[keep].unique():
        inter = ((predicted == s) & (target == s) & keep).sum()
        union = (((predicted == s) & keep) | (target == s)).sum()
        ious.append(inter / union)
    expected = 1 - torch.stack(ious).float().mean()
    assert lovasz_softmax(hard, target).item() == pytest.approx(expected.item(), abs=1e-6)


def test_confidence_is_one_minus_normalised_entropy():
    uniform = torch.full((1, 4, 1, 1), 0.25)
    onehot = F.one_hot(torch.tensor([[[2]]]), 4).permute(0, 3, 1, 2).float()
    assert confidence(uniform).item() == pytest.approx(0.0, abs=1e-6)
    assert confidence(onehot).item() == pytest.approx(1.0, abs=1e-6)


def test_perception_loss_is_zero_where_both_streams_are_equally_confident():
    # The same distribution with its classes permuted: equal entropy, KL far from 0, yet Omega = 0.
    p = torch.tensor([0.01, 0.96, 0.02, 0.01])
    student = p.log().view(1, 4, 1, 1).expand(1, 4, 3, 3).contiguous()
    teacher = p[[1, 0, 3, 2]].log().view(1, 4, 1, 1).expand(1, 4, 3, 3).contiguous()
    target = torch.ones(1, 3, 3, dtype=torch.long)
    assert confidence(student.softmax(1)).min() > 0.7
    assert perception_aware_loss(student, teacher, target).item() == pytest.approx(0.0, abs=1e-7)
    assert perception_aware_loss(teacher, student, target).item() == pytest.approx(0.0, abs=1e-7)


def test_perception_loss_hand_computed_and_thresholded():
    teacher_p = torch.tensor([0.97, 0.01, 0.01, 0.01])
    student_p = torch.tensor([0.4, 0.3, 0.2, 0.1])
    teacher = teacher_p.log().view(1, 4, 1, 1)
    student = student_p.log().view(1, 4, 1, 1)
    target = torch.ones(1, 1, 1, dtype=torch.long)
    entropy = lambda p: -(p * p.log()).sum() / math.log(4)  # noqa: E731
    omega = (1 - entropy(teacher_p)) - (1 - entropy(student_p))
    kl = (teacher_p * (teacher_p / student_p).log()).sum()  # the distillation divergence, Eq. (7)
    got = perception_aware_loss(student, teacher, target, tau=0.7)
    assert got.item() == pytest.approx((omega * kl).item(), rel=1e-5)
    # The confident stream learns nothing from the unsure one (Omega clipped at 0) ...
    assert perception_aware_loss(teacher, student, target).item() == 0.0
    # ... and a teacher below tau teaches nothing.
    assert perception_aware_loss(student, teacher, target, tau=0.99).item() == 0.0
    # Unlabelled pixels do not count.
    assert perception_aware_loss(student, teacher, torch.zeros_like(target)).item() == 0.0


def test_perception_loss_moves_only_the_student():
    teacher = torch.tensor([4.0, 0.0, 0.0]).view(1, 3, 1, 1).requires_grad_()
    student = torch.tensor([0.5, 0.2, 0.0]).view(1, 3, 1, 1).requires_grad_()
    perception_aware_loss(student, teacher, torch.ones(1, 1, 1, dtype=torch.long)).backward()
    assert student.grad.abs().sum() > 0
    assert teacher.grad is None


def test_class_weights_favour_rare_classes():
    counts = np.array([1000, 800, 150, 50])
    alpha = class_weights(counts).numpy()
    freq = counts[1:] / counts[1:].sum()
    assert alpha[0] == 0
    assert alpha[1] < alpha[2] < alpha[3] == pytest.approx(1.0)
    assert alpha[1] == pytest.approx(np.log1p(1 / (freq[0] + 0.001)) / np.log1p(1 / (freq[2] + 0.001)), rel=1e-5)


def test_combined_loss_starts_at_equation_17_and_lidar_only_has_two_terms():
    lidar, target = _random_batch(seed=1)
    camera, _ = _random_batch(seed=2)
    loss = EPMFLoss(LossSettings(lovasz=1.0, perception=0.5))
    total, terms = loss(lidar, camera, target)
    expected = (terms["lidar_focal"] + terms["camera_focal"] + terms["lidar_lovasz"] + terms["camera_lovasz"]
                + 0.5 * (terms["lidar_perception"] + terms["camera_perception"]))
    assert total.item() == pytest.approx(expected.item(), rel=1e-6)  # s = 0: exp(-s) = 1, s / 2 = 0
    assert terms["task"].item() == pytest.approx(expected.item(), rel=1e-6)
    total.backward()
    assert loss.log_vars.grad.abs().sum() > 0

    baseline = EPMFLoss(camera=False)
    total, terms = baseline(lidar, None, target)
    assert set(terms) == {"lidar_focal", "lidar_lovasz", "task"}
    assert total.item() == pytest.approx((terms["lidar_focal"] + terms["lidar_lovasz"]).item(), rel=1e-6)


def test_learned_weights_follow_kendall():
    lidar, target = _random_batch(seed=1)
    loss = EPMFLoss(camera=False)
    with torch.no_grad():
        loss.log_vars.copy_(torch.tensor([1.0, -0.5]))
    total, terms = loss(lidar, None, target)
    expected = (math.exp(-1.0) * terms["lidar_focal"] + 0.5 + math.exp(0.5) * terms["lidar_lovasz"] - 0.25)
    assert total.item() == pytest.approx(expected.item(), rel=1e-6)


def test_gradients_reach_both_streams_and_the_fusion_blocks():
    from epmf_ros.nn.models import build_model
    from epmf_ros.nn.presets import preset

    torch.manual_seed(0)
    model = build_model("epmf", preset("small"))
    lidar = torch.randn(1, 5, 64, 128) * (torch.rand(1, 1, 64, 128) < 0.3)
    rgb = torch.randn(1, 3, 64, 128)
    target = torch.randint(1, 20, (1, 64, 128)) * (lidar[:, 0] != 0)
    out = model(lidar, rgb)
    total, _ = EPMFLoss()(out.lidar, out.camera, target)
    total.backward()

    def reached(module):
        grads = [p.grad for p in module.parameters()]
        return all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0

    assert reached(model.camera_stream_encoder)
    assert reached(model.camera_stream_decoder)
    assert reached(model.lidar_stream.downCntx)
    for i in range(1, 5):
        block = getattr(model.lidar_stream, f"fusionblock_{i}")
        assert reached(block), f"fusion block {i} got no gradient"
