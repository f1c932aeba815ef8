"""The *a contrario* cGAN objective (thesis ch3, eq:ac_loss, eq:overall_loss, eq:HingleLoss).

A conditional discriminator ``D(x, y)`` sees four pairings:

* real-conditional       ``(x, y)``        — should read *real*;
* generated-conditional  ``(x, G(x))``     — should read *fake*;
* real-a-contrario       ``(x̃, y)``        — should read *fake* (the a contrario term);
* generated-a-contrario  ``(x̃, G(x))``     — should read *fake* (the a contrario term),

where ``x̃`` is *another* sample's condition. The classic cGAN (eq:classic_loss) trains D on
the first two only; eq:overall_loss adds eq:ac_loss, the last two. With the appendix's weights
``λ₁..λ₄`` (:data:`LAMBDA_STRATEGIES`) the discriminator minimises

``λ₁ ℓ_real(D(x, y)) + λ₂ ℓ_fake(D(x, G(x))) + λ₃ ℓ_fake(D(x̃, y)) + λ₄ ℓ_fake(D(x̃, G(x)))``

with ``ℓ`` the BCE pair (``ℓ_real(s) = −log σ(s)``, ``ℓ_fake(s) = −log(1 − σ(s))``, eq:ac_loss)
or the hinge pair (``ℓ_real(s) = max(0, 1 − s)``, ``ℓ_fake(s) = max(0, 1 + s)``, eq:HingleLoss),
or LSGAN's; the baseline is the same with ``λ₃ = λ₄ = 0``. The generator's side is the classic
one in both (the a contrario term is maximised over D only): ``ℓ_real(D(x, G(x)))`` (BCE: the
non-saturating ``−log σ``) or ``−D(x, G(x))`` for hinge.

``x̃`` comes from a **derangement** of the batch (a permutation without fixed point, drawn
uniformly among derangements): no sample is paired with its own condition and every condition
is used once (shuffling without replacement). A batch of one has no derangement: the caller
passes ``other``, a condition taken from another sample (the datasets of
:mod:`depthcast.experiments.ch3` return one with each item). Class labels (single-label→image)
are replaced by a uniformly drawn *different* class (:func:`acontrario_labels`), since two
samples of a batch may share a class.

Scores are raw logits, possibly a list of maps (multi-scale discriminators): every loss is the
mean over the entries of a map, averaged over the maps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F

from depthcast.losses.gan import GAN_LOSSES, GanLossKind

PAIRINGS = ("real_conditional", "generated_conditional", "real_acontrario", "generated_acontrario")
# Judged real by D when the logit is above this (σ(s) > 1/2 for BCE; the hinge's midpoint is 0 too).
DECISION_THRESHOLD = 0.0


def _hinge_real(s: torch.Tensor) -> torch.Tensor:
    return F.relu(1.0 - s).mean()


def _hinge_fake(s: torch.Tensor) -> torch.Tensor:
    return F.relu(1.0 + s).mean()


HINGE = GanLossKind(_hinge_real, _hinge_fake)
LOSS_KINDS: dict[str, GanLossKind] = {**GAN_LOSSES, "hinge": HINGE}


class Lambdas(NamedTuple):
    """Weights of the four pairings' terms (appendix, "Loss function analysis")."""

    real_conditional: float
    generated_conditional: float
    real_acontrario: float
    generated_acontrario: float

    @property
    def uses_acontrario(self) -> bool:
        return self.real_acontrario > 0 or self.generated_acontrario > 0


# Strategy 1: equal contribution; 2: "true" and "fake" balanced (1 real pairing vs 3 fake ones);
# 3: only the real-a-contrario term. "baseline": the classic cGAN, the same without eq:ac_loss.
LAMBDA_STRATEGIES: dict[str, Lambdas] = {
    "baseline": Lambdas(1.0, 1.0, 0.0, 0.0),
    "strategy1": Lambdas(1.0, 1.0, 1.0, 1.0),
    "strategy2": Lambdas(1.0, 1 / 3, 1 / 3, 1 / 3),
    "strategy3": Lambdas(0.5, 0.5, 0.5, 0.0),
}


def lambdas(strategy: str) -> Lambdas:
    try:
        return LAMBDA_STRATEGIES[strategy]
    except KeyError:
        raise ValueError(f"unknown λ strategy {strategy!r}; known: {', '.join(LAMBDA_STRATEGIES)}") from None


def loss_kind(kind: str) -> GanLossKind:
    try:
        return LOSS_KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown GAN loss {kind!r}; known: {', '.join(sorted(LOSS_KINDS))}") from None


# ----------------------------------------------------------------------------- a contrario pairs


def derangement(n: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """A uniformly random permutation of ``range(n)`` without fixed point (``perm[i] != i``).

    Rejection sampling: a random permutation is a derangement with probability → 1/e, so a few
    draws suffice. ``n < 2`` has none: :class:`ValueError` (use another sample's condition).
    """
    if n < 2:
        raise ValueError(f"a batch of {n} has no derangement; pair with another sample's condition instead")
    ar = torch.arange(n)
    while True:
        perm = torch.randperm(n, generator=generator)
        if not bool((perm == ar).any()):
            return perm


def acontrario_conditions(x: torch.Tensor, other: torch.Tensor | None = None,
                          generator: torch.Generator | None = None) -> torch.Tensor:
    """``x̃`` for a batch of conditions ``x``: ``x`` deranged along the batch, or ``other`` (the
    condition of another sample, one per item) for a batch of one."""
    if len(x) >= 2:
        return x[derangement(len(x), generator).to(x.device)]
    if other is None:
        raise ValueError("a batch of one needs `other`: a condition taken from another sample")
    if other.shape != x.shape:
        raise ValueError(f"`other` has shape {tuple(other.shape)}, the conditions {tuple(x.shape)}")
    return other


def acontrario_labels(labels: torch.Tensor, num_classes: int, generator: torch.Generator | None = None
                      ) -> torch.Tensor:
    """A uniformly drawn class different from each label (class-conditional a contrario)."""
    if num_classes < 2:
        raise ValueError("a contrario labels need at least two classes")
    shift = torch.randint(1, num_classes, labels.shape, generator=generator).to(labels.device)
    return (labels + shift) % num_classes


# --------------------------------------------------------------------------------------- losses

Scores = torch.Tensor | Sequence[torch.Tensor]


def _maps(scores: Scores) -> list[torch.Tensor]:
    return [scores] if isinstance(scores, torch.Tensor) else list(scores)


def _apply(fn: Callable[[torch.Tensor], torch.Tensor], scores: Scores) -> torch.Tensor:
    maps = _maps(scores)
    return sum(fn(s) for s in maps) / len(maps)


def pairing_losses(scores: dict[str, Scores], kind: str = "bce") -> dict[str, torch.Tensor]:
    """Each pairing's own D loss: ``ℓ_real`` for real-conditional, ``ℓ_fake`` for the others.

    ``scores`` maps pairing names (:data:`PAIRINGS`) to D's outputs; missing pairings are skipped.
    """
    k = loss_kind(kind)
    unknown = set(scores) - set(PAIRINGS)
    if unknown:
        raise ValueError(f"unknown pairing(s) {', '.join(sorted(unknown))}; known: {', '.join(PAIRINGS)}")
    return {name: _apply(k.real if name == "real_conditional" else k.fake, s) for name, s in scores.items()}


def discriminator_loss(scores: dict[str, Scores], weights: Lambdas, kind: str = "bce"
                       ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """eq:overall_loss (or eq:HingleLoss) as D's loss to minimise, weighted by ``weights``.

    Returns (loss, per-pairing losses detached). The a contrario pairings must be present when
    their weight is non-zero; when their weight is zero they may be passed for logging only
    (they then add nothing to the loss nor to its gradient).
    """
    losses = pairing_losses(scores, kind)
    total = torch.zeros((), device=next(iter(losses.values())).device)
    for name, w in zip(PAIRINGS, weights):
        if w == 0:
            continue
        if name not in losses:
            raise ValueError(f"pairing {name} has weight {w} but no scores")
        total = total + w * losses[name]
    return total, {k: v.detach() for k, v in losses.items()}


def generator_adversarial_loss(scores_fake: Scores, kind: str = "bce") -> torch.Tensor:
    """G's adversarial term on ``D(x, G(x))``: non-saturating BCE / LSGAN ``ℓ_real``; hinge ``−D``."""
    if kind == "hinge":
        return _apply(lambda s: -s.mean(), scores_fake)
    return _apply(loss_kind(kind).real, scores_fake)


def judged_real(scores: torch.Tensor) -> torch.Tensor:
    """Boolean map: D's decision per patch (logit above :data:`DECISION_THRESHOLD`)."""
    return scores > DECISION_THRESHOLD
