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
    perception_aware_loss_authors,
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


# ---- the authors' recipe -------------------------------------------------------------------------------


def _logits_of(*probabilities):
    """(1, S, 1, N) logits whose softmax over S is each given distribution (one per pixel)."""
    return torch.tensor(probabilities, dtype=torch.float32).log().T[None, :, None, :]


def test_authors_focal_clamps_p_at_1e_minus_6():
    # Pixel 1: class 2 at p = e^-25 / (2 + e^-25), about 7e-12; pixel 2: class 1 at p = 0.8; pixel 3 unlabelled.
    rows = torch.stack([torch.tensor([0.0, 0.0, -25.0]), torch.tensor([0.1, 0.8, 0.1]).log(), torch.zeros(3)])
    logits = rows.T[None, :, :, None]  # (1, 3, 3, 1)
    target = torch.tensor([[[2], [1], [0]]])
    clamped = -math.log(1e-6)  # (1 - 7e-12)^2 = 1 to 1e-11: FL = -log(1e-6) = 13.8155
    expected = (clamped + 0.2 ** 2 * -math.log(0.8)) / 2  # (1/K) sum over the K = 2 labelled pixels
    got = focal_loss(logits, target, p_min=1e-6)
    assert got.item() == pytest.approx(expected, rel=1e-6)
    assert got.item() == pytest.approx(6.912218, rel=1e-6)
    assert focal_loss(logits, target).item() == pytest.approx((25 + math.log(2) + 0.04 * -math.log(0.8)) / 2,
                                                              rel=1e-4)  # log-softmax: unbounded
    logits.requires_grad_()
    focal_loss(logits, target, p_min=1e-6).backward()
    assert logits.grad[0, :, 0, 0].abs().max() < 1e-9  # below the clamp: no gradient through the log


def test_authors_perception_loss_hand_computed_over_every_pixel_and_class():
    # S = 2, Q = 2 pixels, neither labelled. Pixel 1: the teacher is sure (0.99, 0.01), the student not at
    # all (0.5, 0.5); pixel 2: the teacher is unsure (0.5, 0.5), under tau.
    teacher = _logits_of((0.99, 0.01), (0.5, 0.5))
    student = _logits_of((0.5, 0.5), (0.9, 0.1))
    h_t = -(0.99 * math.log(0.99) + 0.01 * math.log(0.01)) / math.log(2)  # Eq. (5): 0.080793
    omega = (1 - h_t) - 0.0  # Eq. (6): C_teacher - C_student = 0.919207 (C_teacher >= 0.7)
    kl = 0.99 * math.log(0.99 / 0.5) + 0.01 * math.log(0.01 / 0.5)  # 0.637146
    expected = (omega * kl + 0.0) / (2 * 2)  # Eq. (7) with 1/Q, and the mean over the S = 2 classes
    got = perception_aware_loss_authors(student, teacher, tau=0.7)
    assert got.item() == pytest.approx(expected, rel=1e-5)
    assert got.item() == pytest.approx(0.146416, rel=1e-4)
    # The other direction: pixel 2's student (C = 1 - H(0.9) = 0.531) is under tau, pixel 1's teacher is not
    # more sure than the student there: 0.
    assert perception_aware_loss_authors(teacher, student, tau=0.7).item() == 0.0
    # tau is inclusive (the authors' >=): a teacher exactly at the threshold still teaches.
    assert perception_aware_loss_authors(student, teacher, tau=1 - h_t - 1e-7).item() == pytest.approx(
        expected, rel=1e-4)


def test_authors_perception_loss_detaches_nothing():
    # Autograd against central differences of the loss in both inputs: a detached teacher or Omega would
    # give other (for the teacher: no) gradients.
    gen = torch.Generator().manual_seed(0)
    teacher = (torch.randn(1, 3, 2, 2, generator=gen, dtype=torch.float64) * 0.3)
    teacher[:, 0] += 4.0  # confident (C > 0.7), away from the threshold
    student = torch.randn(1, 3, 2, 2, generator=gen, dtype=torch.float64) * 0.5
    t, s = teacher.clone().requires_grad_(), student.clone().requires_grad_()
    perception_aware_loss_authors(s, t).backward()
    assert t.grad.abs().max() > 1e-4
    cases = ((lambda x: perception_aware_loss_authors(x, teacher), student, s.grad),
             (lambda x: perception_aware_loss_authors(student, x), teacher, t.grad))
    for loss_of, value, grad in cases:
        for index in [(0, 0, 0, 0), (0, 1, 1, 0), (0, 2, 0, 1), (0, 0, 1, 1)]:
            up, down = value.clone(), value.clone()
            up[index] += 1e-2
            down[index] -= 1e-2
            numeric = (loss_of(up) - loss_of(down)).item() / 2e-2
            assert grad[index].item() == pytest.approx(numeric, rel=2e-2, abs=2e-5), index


def test_authors_class_weights_use_eps_1e_minus_8():
    counts = np.array([500, 90, 10])  # unlabelled, then two classes: f = 0.9, 0.1
    alpha = class_weights(counts, eps=1e-8).numpy()
    w1, w2 = 1 / (0.9 + 1e-8), 1 / (0.1 + 1e-8)
    assert alpha[0] == 0.0 and alpha[2] == pytest.approx(1.0)
    assert alpha[1] == pytest.approx(math.log(1 + w1) / math.log(1 + w2), rel=1e-6)  # 0.311612
    assert alpha[1] == pytest.approx(0.311612, rel=1e-5)


def test_authors_uncertainty_weighting_from_one_sixth():
    lidar, target = _random_batch(seed=1)
    camera, _ = _random_batch(seed=2)
    loss = EPMFLoss(recipe="authors")
    assert loss.log_vars is None and torch.allclose(loss.sigmas, torch.full((6,), 1 / 6))
    total, terms = loss(lidar, camera, target)
    plain = sum(terms[name] for name in loss.names)  # no lambda, gamma: the learned weights replace them
    # L / (2 sigma^2) + log(1 + sigma^2) per term at sigma = 1/6: 18 L + log(37/36).
    assert total.item() == pytest.approx(18 * plain.item() + 6 * math.log(37 / 36), rel=1e-6)
    total.backward()
    assert loss.sigmas.grad.abs().min() > 0

    baseline = EPMFLoss(camera=False, recipe="authors")
    with torch.no_grad():
        baseline.sigmas.copy_(torch.tensor([0.5, 2.0]))
    total, terms = baseline(lidar, None, target)
    expected = (terms["lidar_focal"] / 0.5 + math.log(1.25) + terms["lidar_lovasz"] / 8 + math.log(5))
    assert total.item() == pytest.approx(expected.item(), rel=1e-6)
    assert baseline.weights().tolist() == pytest.approx([2.0, 0.125])


def test_authors_perception_terms_see_unlabelled_pixels_and_epmf_ros_does_not():
    lidar, target = _random_batch(seed=3)
    camera, _ = _random_batch(seed=4)
    changed = torch.where((target == 0)[:, None], 0.0, camera)  # only pixels with no label
    for recipe, differs in (("authors", True), ("epmf_ros", False)):
        loss = EPMFLoss(recipe=recipe)
        a, b = loss.terms(lidar, camera, target), loss.terms(lidar, changed, target)
        assert (a["lidar_perception"] != b["lidar_perception"]).item() is differs, recipe
        assert torch.equal(a["camera_focal"], b["camera_focal"])


def test_unknown_recipe_is_refused():
    with pytest.raises(ValueError, match="recipe 'paper'"):
        EPMFLoss(recipe="paper")
