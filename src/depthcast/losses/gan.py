"""Adversarial losses and the CycleGAN reconstruction terms (thesis background, eq:GAN_ and L_cyc).

Discriminators output raw scores (logits); a loss *kind* says how they are read:

* ``bce``   — the original minimax GAN (eq:GAN_) with the non-saturating generator loss
  ``−log D(G(x))``, as binary cross-entropy on logits;
* ``lsgan`` — least squares (Mao et al. 2017), the loss CycleGAN trains with: D regresses real
  patches to 1 and fakes to 0, G pushes its fakes to 1.

New kinds (hinge, the *a contrario* terms) register a pair of functions in :data:`GAN_LOSSES`:
``real(scores)`` is the loss of scores that should read "real", ``fake(scores)`` of scores that
should read "fake". Everything below goes through that table. Every loss is a mean over all
score-map entries (one per PatchGAN patch).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch
import torch.nn.functional as F


class GanLossKind(NamedTuple):
    real: Callable[[torch.Tensor], torch.Tensor]  # loss of scores that should be judged real
    fake: Callable[[torch.Tensor], torch.Tensor]  # loss of scores that should be judged fake


def _bce_real(s: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(s, torch.ones_like(s))


def _bce_fake(s: torch.Tensor) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(s, torch.zeros_like(s))


def _ls_real(s: torch.Tensor) -> torch.Tensor:
    return F.mse_loss(s, torch.ones_like(s))


def _ls_fake(s: torch.Tensor) -> torch.Tensor:
    return F.mse_loss(s, torch.zeros_like(s))


GAN_LOSSES: dict[str, GanLossKind] = {
    "bce": GanLossKind(_bce_real, _bce_fake),
    "lsgan": GanLossKind(_ls_real, _ls_fake),
}


def _kind(kind: str) -> GanLossKind:
    try:
        return GAN_LOSSES[kind]
    except KeyError:
        raise ValueError(f"unknown GAN loss {kind!r}; known: {', '.join(sorted(GAN_LOSSES))}") from None


def discriminator_loss(scores_real: torch.Tensor, scores_fake: torch.Tensor, kind: str = "lsgan") -> torch.Tensor:
    """Thesis eq:GAN_, the discriminator's side (as a loss to minimise):
    ``−E[log D(y)] − E[log(1 − D(G(x)))]`` for ``bce``; ``E[(D(y) − 1)²] + E[D(G(x))²]`` for ``lsgan``.
    ``scores_fake`` must come from detached fakes when only D is to be updated."""
    k = _kind(kind)
    return k.real(scores_real) + k.fake(scores_fake)


def generator_loss(scores_fake: torch.Tensor, kind: str = "lsgan") -> torch.Tensor:
    """Thesis eq:GAN_, the generator's side: the fakes should be judged real
    (non-saturating ``−E[log D(G(x))]`` for ``bce``; ``E[(D(G(x)) − 1)²]`` for ``lsgan``)."""
    return _kind(kind).real(scores_fake)


def cycle_consistency_loss(real: torch.Tensor, reconstructed: torch.Tensor) -> torch.Tensor:
    """One direction of the thesis's L_cyc: ``E |F(G(x)) − x|₁`` (mean absolute error)."""
    return (reconstructed - real).abs().mean()


def identity_loss(mapped: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """CycleGAN's identity term for one generator: ``E |G(y) − y|₁`` with y already of G's target
    domain (Zhu et al. 2017, sec. 5.2; keeps colours of target-domain inputs)."""
    return (mapped - real).abs().mean()
