"""Class-conditional GAN for single-label→image (tab:biggan_table), BigGAN-style (Brock et al. 2019),
and the small classifier that scores it.

* :class:`BigGanGenerator` — ``z`` (dim ``z_dim``) and a class → ``(4·2^n_blocks)²`` image in [-1, 1]:
  a linear layer to a 4×4 map, residual up-blocks whose batch norms are *class-conditional*
  (gain and bias predicted from ``[shared class embedding, z chunk]``, BigGAN's hierarchical
  latent), then BN-ReLU-conv-tanh.
* :class:`ProjectionDiscriminator` — residual down-blocks with spectral norm, ReLU, sum pooling,
  and the projection output of Miyato & Koyama 2018: ``D(c, y) = w·h(y) + ⟨e(c), h(y)⟩``.
  Signature ``D(x, y)`` with ``x`` the class labels (the condition) and ``y`` the images, as
  every chapter-3 discriminator; it returns a :class:`depthcast.models.pix2pix.DOut` with one
  ``(B, 1)`` score map.
* :class:`Classifier` — a small VGG-style CNN trained here on the real images; its softmax gives
  the accuracy and the Inception Score, its penultimate features the FID (no Inception weights
  offline: the tables say so).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils import spectral_norm

from depthcast.models.pix2pix import DOut


class ConditionalBatchNorm(nn.Module):
    def __init__(self, channels: int, cond_dim: int):
        super().__init__()
        self.bn = nn.BatchNorm2d(channels, affine=False)
        self.gain = nn.Linear(cond_dim, channels)
        self.bias = nn.Linear(cond_dim, channels)
        nn.init.zeros_(self.gain.weight), nn.init.zeros_(self.gain.bias)
        nn.init.zeros_(self.bias.weight), nn.init.zeros_(self.bias.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        g = 1 + self.gain(cond)[:, :, None, None]
        return self.bn(x) * g + self.bias(cond)[:, :, None, None]


class GBlock(nn.Module):
    def __init__(self, cin: int, cout: int, cond_dim: int):
        super().__init__()
        self.bn0, self.c0 = ConditionalBatchNorm(cin, cond_dim), nn.Conv2d(cin, cout, 3, padding=1)
        self.bn1, self.c1 = ConditionalBatchNorm(cout, cond_dim), nn.Conv2d(cout, cout, 3, padding=1)
        self.sc = nn.Conv2d(cin, cout, 1)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = F.interpolate(F.relu(self.bn0(x, cond)), scale_factor=2, mode="nearest")
        h = self.c1(F.relu(self.bn1(self.c0(h), cond)))
        return h + self.sc(F.interpolate(x, scale_factor=2, mode="nearest"))


class BigGanGenerator(nn.Module):
    def __init__(self, num_classes: int, z_dim: int = 64, ch: int = 64, embed_dim: int = 32, n_blocks: int = 3):
        super().__init__()
        self.z_dim, self.n_blocks = z_dim, n_blocks
        if z_dim % (n_blocks + 1):
            raise ValueError(f"z_dim ({z_dim}) must split into {n_blocks + 1} equal chunks")
        self.chunk = z_dim // (n_blocks + 1)
        self.embed = nn.Embedding(num_classes, embed_dim)
        self.linear = nn.Linear(self.chunk, 4 * 4 * ch * 4)
        self.ch = ch
        chans = [ch * 4] + [max(ch * 4 // 2**(i + 1), ch) for i in range(n_blocks)]
        self.blocks = nn.ModuleList(GBlock(chans[i], chans[i + 1], embed_dim + self.chunk) for i in range(n_blocks))
        self.out = nn.Sequential(nn.BatchNorm2d(chans[-1]), nn.ReLU(True), nn.Conv2d(chans[-1], 3, 3, padding=1),
                                 nn.Tanh())

    def forward(self, z: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        zs = torch.split(z, self.chunk, dim=1)
        e = self.embed(labels)
        h = self.linear(zs[0]).view(len(z), self.ch * 4, 4, 4)
        for block, zc in zip(self.blocks, zs[1:]):
            h = block(h, torch.cat([e, zc], dim=1))
        return self.out(h)


class DBlock(nn.Module):
    def __init__(self, cin: int, cout: int, down: bool = True, first: bool = False):
        super().__init__()
        self.c0 = spectral_norm(nn.Conv2d(cin, cout, 3, padding=1))
        self.c1 = spectral_norm(nn.Conv2d(cout, cout, 3, padding=1))
        self.sc = spectral_norm(nn.Conv2d(cin, cout, 1))
        self.down, self.first = down, first

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x if self.first else F.relu(x)
        h = self.c1(F.relu(self.c0(h)))
        s = self.sc(x)
        if self.down:
            h, s = F.avg_pool2d(h, 2), F.avg_pool2d(s, 2)
        return h + s


class ProjectionDiscriminator(nn.Module):
    def __init__(self, num_classes: int, ch: int = 64, n_blocks: int = 3):
        super().__init__()
        chans = [3] + [ch * min(2**i, 4) for i in range(n_blocks)] + [ch * min(2**(n_blocks - 1), 4)]
        self.blocks = nn.ModuleList(DBlock(chans[i], chans[i + 1], down=i < n_blocks, first=i == 0)
                                    for i in range(n_blocks + 1))
        self.linear = spectral_norm(nn.Linear(chans[-1], 1))
        self.embed = spectral_norm(nn.Embedding(num_classes, chans[-1]))

    def forward(self, labels: torch.Tensor, images: torch.Tensor) -> DOut:
        h = images
        feats = []
        for b in self.blocks:
            h = b(h)
            feats.append(h)
        h = F.relu(h).sum(dim=(2, 3))
        score = self.linear(h) + (self.embed(labels) * h).sum(1, keepdim=True)
        return DOut([score], [feats])


class Classifier(nn.Module):
    """Small VGG-style CNN for 32×32 (or 16×16) images in [0, 1]: ``forward`` gives logits, :meth:`features`
    the pooled penultimate features (the FID's feature space)."""

    def __init__(self, num_classes: int, width: int = 32):
        super().__init__()

        def block(cin, cout):
            return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(True),
                                 nn.Conv2d(cout, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.ReLU(True),
                                 nn.MaxPool2d(2))

        self.body = nn.Sequential(block(3, width), block(width, 2 * width), block(2 * width, 4 * width))
        self.head = nn.Linear(4 * width, num_classes)

    def features(self, images01: torch.Tensor) -> torch.Tensor:
        return self.body(images01 * 2 - 1).mean(dim=(2, 3))

    def forward(self, images01: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(images01))
