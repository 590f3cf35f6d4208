"""The training objective (Sec. 3.3-3.4): focal, Lovasz-softmax and perception-aware losses on both streams,
combined by learned homoscedastic-uncertainty weights (Kendall et al.) on top of Eq. (17)'s coefficients.

Two recipes (`EPMFLoss(recipe=...)`, the training config's `recipe`):
- "epmf_ros" (the shipped models'): the perception-aware loss over the labelled pixels, teacher and Omega
  detached; weights exp(-s) L + s / 2 from s = 0 on top of lambda and gamma; focal on log-softmax.
- "authors" (the authors' public training code): the perception-aware loss averaged over every pixel and
  every class (divided by Q S), nothing detached, Omega where the teacher's confidence >= tau; weights
  L / (2 sigma^2) + log(1 + sigma^2) from sigma = 1/n (1/6 for EPMF's six terms) on the plain terms (the
  learned weights stand in for lambda and gamma); focal on p clamped at 1e-6; class weights with eps 1e-8.

Conventions: logits are (B, S, H, W) (or (P, S) rows with (P,) labels); the label image is (B, H, W) int64
with 0 = unlabelled, and only labelled pixels count (the paper's K, and in "epmf_ros" its Q taken over
labelled pixels: a pixel with no point has no target and no LiDAR evidence), except in the authors'
perception-aware terms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

IGNORE = 0  # training id of "unlabeled"


def _labelled(tensor: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, S) rows of the labelled pixels of a (B, S, H, W) (or already (P, S)) tensor, and their (P,) labels.

    Gathering first keeps every later op at the labelled pixels' size (a tenth of the image or less)."""
    keep = target != IGNORE
    return tensor.movedim(1, -1)[keep], target[keep]


def focal_loss(
    logits: torch.Tensor, target: torch.Tensor, alpha: torch.Tensor | None = None, gamma: float = 2.0,
    p_min: float | None = None,
) -> torch.Tensor:
    """Eq. (11)-(12): (1/K) sum alpha_s 1{Y=s} FL(O_s), FL(p) = -(1-p)^gamma log p, over the K labelled
    pixels. gamma = 0 is class-weighted cross-entropy divided by K (not by the sum of weights).

    p_min (the authors' recipe: 1e-6): log p taken of p clamped at p_min, p from the softmax, so a pixel
    whose target probability is below p_min adds a bounded loss and no gradient through the log."""
    rows, labels = _labelled(logits, target)
    if len(labels) == 0:
        return logits.sum() * 0.0
    if p_min is None:
        log_p = F.log_softmax(rows.float(), dim=1).gather(1, labels[:, None])[:, 0]
        p = log_p.exp()
    else:
        p = torch.softmax(rows.float(), dim=1).gather(1, labels[:, None])[:, 0]
        log_p = p.clamp(min=p_min).log()
    loss = -log_p if gamma == 0 else -((1.0 - p).clamp(min=0.0) ** gamma) * log_p
    if alpha is not None:
        loss = loss * alpha.to(loss.dtype)[labels]
    return loss.mean()


def lovasz_grad(gt_sorted: torch.Tensor) -> torch.Tensor:
    """Gradient of the Lovasz extension of the Jaccard loss w.r.t. errors sorted in decreasing order
    (Berman et al., Alg. 1), for each column (class) of a P x C indicator matrix at once."""
    gts = gt_sorted.sum(0)
    intersection = gts - gt_sorted.cumsum(0)
    union = gts + (1.0 - gt_sorted).cumsum(0)
    jaccard = 1.0 - intersection / union
    return torch.cat((jaccard[:1], jaccard[1:] - jaccard[:-1]), dim=0)


def lovasz_softmax(
    probabilities: torch.Tensor, target: torch.Tensor, classes: str = "present"
) -> torch.Tensor:
    """Eq. (13)-(16): the mean over classes of the Lovasz extension of the Jaccard loss of the error vector
    m(s) (1 - O_s where Y = s, O_s elsewhere) over the labelled pixels of the batch.

    classes="present" averages over the classes in the labels (SalsaNext's and the authors' choice: a class
    absent from a crop has no Jaccard index); "all" over classes 1..S-1.
    """
    rows, labels = _labelled(probabilities, target)
    if len(labels) == 0:
        return probabilities.sum() * 0.0
    n_classes = rows.shape[1]
    chosen = labels.unique() if classes == "present" else torch.arange(1, n_classes, device=rows.device)
    chosen = chosen[chosen != IGNORE]
    fg = (labels[:, None] == chosen[None, :]).to(rows.dtype)  # P x C'
    errors = (fg - rows[:, chosen]).abs()  # m(s), Eq. (14)
    errors_sorted, order = errors.sort(dim=0, descending=True)
    fg_sorted = fg.gather(0, order)
    return (errors_sorted * lovasz_grad(fg_sorted)).sum(0).mean()


def confidence(probabilities: torch.Tensor, dim: int = 1, eps: float = 1e-12) -> torch.Tensor:
    """Perceptual confidence C = 1 - E, E the entropy normalised by log S (Eq. 5), over the class axis; log p
    of p clamped at eps (the authors: 1e-8)."""
    p = probabilities.clamp(min=eps)
    entropy = -(probabilities * p.log()).sum(dim) / math.log(probabilities.shape[dim])
    return 1.0 - entropy


def perception_aware_loss(
    student_logits: torch.Tensor, teacher_logits: torch.Tensor, target: torch.Tensor, tau: float = 0.7
) -> torch.Tensor:
    """Eq. (6)-(9) for one stream (the student) learning from the other (the teacher):
    (1/Q) sum Omega * D_KL, Omega = max(C_teacher - C_student, 0) where C_teacher > tau.

    The teacher's prediction and Omega are constants (detached): each stream's loss moves only that stream,
    as the paper's two separate terms intend. The divergence is the distillation one the paper cites
    (Hinton et al.), sum O_teacher log(O_teacher / O_student); the paper's D_KL(O~ || O) lists the student
    first as PyTorch's kl_div(input, target) does. The other direction grows without bound where the
    teacher is certain (log of its near-zero probabilities) and swamps the other terms.
    """
    student, _ = _labelled(student_logits, target)
    teacher, _ = _labelled(teacher_logits, target)
    if len(student) == 0:
        return student_logits.sum() * 0.0
    log_s = F.log_softmax(student.float(), dim=1)
    log_t = F.log_softmax(teacher.detach().float(), dim=1)
    p_t = log_t.exp()
    with torch.no_grad():
        c_s, c_t = confidence(log_s.exp(), dim=1), confidence(p_t, dim=1)
        omega = torch.where(c_t > tau, (c_t - c_s).clamp(min=0.0), torch.zeros_like(c_t))  # Eq. (6), (8)
    kl = (p_t * (log_t - log_s)).sum(1)
    return (omega * kl).mean()  # Eq. (7), (9)


def _authors_stream(logits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One stream's (log O, O, log O of O clamped at 1e-8, C) for the authors' perception-aware losses."""
    log_p = F.log_softmax(logits.float(), 1)
    p = log_p.exp()
    return log_p, p, p.clamp(min=1e-8).log(), confidence(p, dim=1, eps=1e-8)  # Eq. (5)


def _authors_term(student: tuple, teacher: tuple, tau: float) -> torch.Tensor:
    _, _, log_s, c_s = student
    log_t, p_t, _, c_t = teacher
    omega = (c_t - c_s).clamp(min=0.0) * (c_t >= tau)  # Eq. (6), (8)
    kl = p_t * (log_t - log_s)  # per class: D_KL's summand
    return (omega[:, None] * kl).mean()  # Eq. (7), (9): 1/Q, and 1/S from the mean over classes


def perception_aware_loss_authors(student_logits: torch.Tensor, teacher_logits: torch.Tensor,
                                  tau: float = 0.7) -> torch.Tensor:
    """Eq. (6)-(9) as the authors' training code computes them, on whole (B, S, H, W) predictions:
    (1/(Q S)) sum_{h,w} Omega sum_s O_teacher (log O_teacher - log O_student), the mean over every pixel,
    labelled or not, and every class; Omega = max(C_teacher - C_student, 0) where C_teacher >= tau.

    Nothing is detached: the divergence and Omega also move the teacher. log O_student and the entropies use
    p clamped at 1e-8. O_teacher log O_teacher is taken with the teacher's log-softmax: the same value, and
    a finite gradient where a probability underflows to 0.
    """
    return _authors_term(_authors_stream(student_logits), _authors_stream(teacher_logits), tau)


def perception_aware_losses_authors(lidar_logits: torch.Tensor, camera_logits: torch.Tensor,
                                    tau: float = 0.7) -> tuple[torch.Tensor, torch.Tensor]:
    """(L~per, L_per) of the authors' recipe, each stream's softmax and confidence computed once."""
    lidar, camera = _authors_stream(lidar_logits), _authors_stream(camera_logits)
    return _authors_term(lidar, camera, tau), _authors_term(camera, lidar, tau)


def class_weights(counts: np.ndarray | Sequence[int], eps: float = 0.001) -> torch.Tensor:
    """alpha_s of Eq. (11) from per-class label counts: the inverse frequency 1 / (f_s + eps) damped by
    log(1 + .) and scaled to a maximum of 1 (the authors' SemanticKITTI weighting, with eps 1e-8 there), 0 for
    the unlabelled class; f_s over the labelled counts. The log keeps a class seen a handful of times from
    dominating Eq. (11)."""
    counts = np.asarray(counts, dtype=np.float64)
    freq = counts / max(counts[1:].sum(), 1.0)
    alpha = np.log1p(1.0 / (freq + eps))
    alpha[0] = 0.0
    alpha /= max(float(alpha.max()), 1e-12)
    return torch.tensor(alpha, dtype=torch.float32)


@dataclass(frozen=True)
class LossSettings:
    tau: float = 0.7  # confidence threshold of Eq. (6), (8)
    focal_gamma: float = 2.0  # the exponent of FL(p) = -(1-p)^2 log p
    lovasz: float = 1.0  # lambda of Eq. (17) (the authors' default)
    perception: float = 0.5  # gamma of Eq. (17) (the authors' default)
    learned_weights: bool = True  # Kendall et al. homoscedastic weighting on top of the coefficients
    log_var_limit: float = 3.0  # |log sigma^2| bound: a term at 0 (Omega all 0 early on) must not run away


RECIPES = ("epmf_ros", "authors")
AUTHORS_FOCAL_P_MIN = 1e-6
AUTHORS_CLASS_EPS = 1e-8


class EPMFLoss(nn.Module):
    """Eq. (17), L = L~foc + L_foc + lambda (L~lov + L_lov) + gamma (L~per + L_per), each term weighted by a
    learned homoscedastic uncertainty (Kendall et al.).

    recipe "epmf_ros": exp(-s_k) c_k L_k + s_k / 2 (the classification form, s_k = log sigma_k^2, starting
    at 0, i.e. at Eq. (17) itself), c_k the coefficients 1, lambda, gamma.
    recipe "authors": L_k / (2 sigma_k^2) + log(1 + sigma_k^2), sigma_k from 1/n for n terms, the plain
    terms (no lambda, gamma); without learned weights both recipes sum c_k L_k.

    Without camera logits (the LiDAR-only baseline) only L~foc and L~lov remain.
    `forward` returns (the objective to minimise, a dict of the unweighted terms and `task`, the plain
    Eq. (17) sum with fixed coefficients, which is what falls when the network learns).
    """

    def __init__(self, settings: LossSettings = LossSettings(), alpha: torch.Tensor | None = None,
                 camera: bool = True, recipe: str = "epmf_ros") -> None:
        super().__init__()
        if recipe not in RECIPES:
            raise ValueError(f"recipe {recipe!r} is not one of {', '.join(RECIPES)}")
        self.settings = settings
        self.recipe = recipe
        self.register_buffer("alpha", alpha if alpha is None else alpha.float())
        self.names = ("lidar_focal", "lidar_lovasz") + (
            ("camera_focal", "camera_lovasz", "lidar_perception", "camera_perception") if camera else ())
        coefficient = {"focal": 1.0, "lovasz": settings.lovasz, "perception": settings.perception}
        self.coefficients = tuple(coefficient[name.split("_")[1]] for name in self.names)
        n = len(self.names)
        learned = settings.learned_weights
        self.log_vars = nn.Parameter(torch.zeros(n)) if learned and recipe == "epmf_ros" else None
        self.sigmas = nn.Parameter(torch.full((n,), 1.0 / n)) if learned and recipe == "authors" else None

    def terms(self, lidar_logits: torch.Tensor, camera_logits: torch.Tensor | None,
              target: torch.Tensor) -> dict[str, torch.Tensor]:
        s = self.settings
        p_min = AUTHORS_FOCAL_P_MIN if self.recipe == "authors" else None
        lidar, labels = _labelled(lidar_logits, target)  # focal and Lovasz work on the labelled (P, S) rows
        terms = {
            "lidar_focal": focal_loss(lidar, labels, self.alpha, s.focal_gamma, p_min),
            "lidar_lovasz": lovasz_softmax(torch.softmax(lidar.float(), 1), labels),
        }
        if "camera_focal" in self.names:
            if camera_logits is None:
                raise ValueError("this loss has camera terms; the model gave no camera logits")
            camera, _ = _labelled(camera_logits, target)
            terms["camera_focal"] = focal_loss(camera, labels, self.alpha, s.focal_gamma, p_min)
            terms["camera_lovasz"] = lovasz_softmax(torch.softmax(camera.float(), 1), labels)
            if self.recipe == "authors":  # every pixel of the whole predictions
                terms["lidar_perception"], terms["camera_perception"] = perception_aware_losses_authors(
                    lidar_logits, camera_logits, s.tau)
            else:
                terms["lidar_perception"] = perception_aware_loss(lidar, camera, labels, s.tau)
                terms["camera_perception"] = perception_aware_loss(camera, lidar, labels, s.tau)
        return terms

    def weights(self) -> torch.Tensor:
        """The learned weights for the training log: exp(-s) (epmf_ros, multiplying c_k L_k), 1 / (2 sigma^2)
        (authors, multiplying L_k), 1 without learned weights."""
        with torch.no_grad():
            if self.log_vars is not None:
                return torch.exp(-self.log_vars)
            if self.sigmas is not None:
                return 1.0 / (2.0 * self.sigmas ** 2)
            return torch.ones(len(self.names))

    def forward(self, lidar_logits: torch.Tensor, camera_logits: torch.Tensor | None,
                target: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        terms = self.terms(lidar_logits, camera_logits, target)
        values = torch.stack([terms[name] for name in self.names])
        weighted = values * torch.tensor(self.coefficients, dtype=values.dtype, device=values.device)
        task = weighted.sum()  # Eq. (17)
        if self.log_vars is not None:
            s = self.log_vars.clamp(-self.settings.log_var_limit, self.settings.log_var_limit)
            total = (torch.exp(-s) * weighted + 0.5 * s).sum()
        elif self.sigmas is not None:
            var = self.sigmas ** 2
            total = (values / (2.0 * var) + torch.log1p(var)).sum()
        else:
            total = task
        return total, {**{k: v.detach() for k, v in terms.items()}, "task": task.detach()}
