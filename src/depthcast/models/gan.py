"""Shared GAN building blocks (chapter 3): ResNet generator, PatchGAN discriminator, N(0, 0.02)
initialisation, image pool, and the CycleGAN family that composes them.

Written for both chapter-3 users: the day→night CycleGAN (unpaired, ResNet generators,
instance norm, no dropout) and the pix2pix / *a contrario* cGANs (paired; conditional
discriminators take ``in_channels = channels(x) + channels(y)``; generators with 1-channel
outputs for depth or label maps, batch norm and dropout as pix2pix). Architectures follow
Johnson et al. 2016 / Zhu et al. 2017 (generator: c7s1-k, two stride-2 convolutions, residual
blocks, two fractionally strided convolutions, c7s1-out) and Isola et al. 2017 (70×70 PatchGAN
for ``n_layers=3``). Generators work in [-1, 1] (tanh output); :func:`to_gan` / :func:`from_gan`
convert from/to the [0, 1] images the rest of the project uses.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import nn

from depthcast.losses.gan import cycle_consistency_loss, discriminator_loss, generator_loss, identity_loss

Norm = Literal["instance", "batch", "none"]


def norm_layer(kind: Norm, channels: int) -> nn.Module:
    """``instance`` (CycleGAN: no affine, no running stats), ``batch`` (pix2pix) or none."""
    if kind == "instance":
        return nn.InstanceNorm2d(channels, affine=False, track_running_stats=False)
    if kind == "batch":
        return nn.BatchNorm2d(channels)
    if kind == "none":
        return nn.Identity()
    raise ValueError(f"unknown norm {kind!r}; choose instance, batch or none")


def init_weights(module: nn.Module, std: float = 0.02) -> nn.Module:
    """Initialise like pix2pix/CycleGAN: conv weights ~ N(0, std), norm scales ~ N(1, std), biases 0."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)):
            nn.init.normal_(m.weight, 0.0, std)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, (nn.BatchNorm2d, nn.InstanceNorm2d)) and m.affine:  # affine=False: no scale to draw
            nn.init.normal_(m.weight, 1.0, std)
            nn.init.zeros_(m.bias)
    return module


def to_gan(images01: torch.Tensor) -> torch.Tensor:
    """[0, 1] images → the generators' [-1, 1] range."""
    return images01 * 2 - 1


def from_gan(images: torch.Tensor) -> torch.Tensor:
    """[-1, 1] generator outputs → [0, 1] images."""
    return (images + 1) / 2


class ResnetBlock(nn.Module):
    """conv3-norm-ReLU-(dropout)-conv3-norm with reflection padding, plus the identity."""

    def __init__(self, channels: int, norm: Norm = "instance", dropout: float = 0.0):
        super().__init__()
        bias = norm == "instance" or norm == "none"  # batch norm's shift makes a bias redundant
        layers: list[nn.Module] = [nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3, bias=bias),
                                   norm_layer(norm, channels), nn.ReLU(True)]
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        layers += [nn.ReflectionPad2d(1), nn.Conv2d(channels, channels, 3, bias=bias), norm_layer(norm, channels)]
        self.body = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class ResnetGenerator(nn.Module):
    """Image-to-image generator of Johnson et al. / CycleGAN: ``(B, in, H, W) → (B, out, H, W)`` in [-1, 1].

    ``H`` and ``W`` must be multiples of ``2 ** n_downsampling``. ``n_blocks`` 9 (256² inputs) or
    6 (128²) in CycleGAN; fewer for the cpu preset. ``out_channels=1`` for depth / single maps.
    """

    def __init__(self, in_channels: int = 3, out_channels: int = 3, ngf: int = 64, n_blocks: int = 9,
                 n_downsampling: int = 2, norm: Norm = "instance", dropout: float = 0.0):
        super().__init__()
        if n_blocks < 0 or n_downsampling < 0:
            raise ValueError("n_blocks and n_downsampling must be non-negative")
        bias = norm != "batch"
        self.stride = 2**n_downsampling
        layers: list[nn.Module] = [nn.ReflectionPad2d(3), nn.Conv2d(in_channels, ngf, 7, bias=bias),
                                   norm_layer(norm, ngf), nn.ReLU(True)]
        ch = ngf
        for _ in range(n_downsampling):
            layers += [nn.Conv2d(ch, ch * 2, 3, stride=2, padding=1, bias=bias), norm_layer(norm, ch * 2),
                       nn.ReLU(True)]
            ch *= 2
        layers += [ResnetBlock(ch, norm, dropout) for _ in range(n_blocks)]
        for _ in range(n_downsampling):
            layers += [nn.ConvTranspose2d(ch, ch // 2, 3, stride=2, padding=1, output_padding=1, bias=bias),
                       norm_layer(norm, ch // 2), nn.ReLU(True)]
            ch //= 2
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(ch, out_channels, 7), nn.Tanh()]
        self.net = nn.Sequential(*layers)
        init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        if h % self.stride or w % self.stride:
            raise ValueError(f"generator input {h}x{w} is not a multiple of {self.stride}")
        return self.net(x)


class PatchDiscriminator(nn.Module):
    """PatchGAN of pix2pix/CycleGAN: a map of real/fake logits, one per (overlapping) patch.

    ``n_layers=3`` gives the 70×70 receptive field. For a conditional (pix2pix) discriminator
    pass ``in_channels = channels(condition) + channels(output)`` and concatenate them.
    Outputs are raw scores (no sigmoid): the adversarial loss decides what they mean.
    """

    def __init__(self, in_channels: int = 3, ndf: int = 64, n_layers: int = 3, norm: Norm = "instance"):
        super().__init__()
        if n_layers < 1:
            raise ValueError("n_layers must be at least 1")
        bias = norm != "batch"
        layers: list[nn.Module] = [nn.Conv2d(in_channels, ndf, 4, stride=2, padding=1), nn.LeakyReLU(0.2, True)]
        mult = 1
        for n in range(1, n_layers + 1):
            prev, mult = mult, min(2**n, 8)
            stride = 2 if n < n_layers else 1
            layers += [nn.Conv2d(ndf * prev, ndf * mult, 4, stride=stride, padding=1, bias=bias),
                       norm_layer(norm, ndf * mult), nn.LeakyReLU(0.2, True)]
        layers.append(nn.Conv2d(ndf * mult, 1, 4, stride=1, padding=1))
        self.net = nn.Sequential(*layers)
        init_weights(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class ImagePool(nn.Module):
    """History of generated images (Shrivastava et al. 2017; CycleGAN's ``pool_size=50``).

    :meth:`query` returns, per image of the batch: while the pool is filling, the image itself
    (and stores it); afterwards, with probability 1/2 a uniformly chosen stored image (which the
    new one replaces), else the new image. The discriminator is then updated on this mix of
    current and past fakes. ``size=0`` turns the pool off. Its contents are buffers, so they
    are saved in and restored from checkpoints with the module's state (exact resume); draws
    use torch's global RNG, which checkpoints also restore.
    """

    def __init__(self, size: int, image_shape: tuple[int, int, int]):
        super().__init__()
        if size < 0:
            raise ValueError("pool size must be non-negative")
        self.size = size
        self.register_buffer("images", torch.zeros(size, *image_shape))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))

    def query(self, batch: torch.Tensor) -> torch.Tensor:
        if self.size == 0:
            return batch
        batch = batch.detach()
        if batch.shape[1:] != self.images.shape[1:]:
            raise ValueError(f"image pool holds {tuple(self.images.shape[1:])}, got {tuple(batch.shape[1:])}")
        out = []
        for img in batch:
            n = int(self.count)
            if n < self.size:
                self.images[n] = img
                self.count += 1
                out.append(img)
            elif float(torch.rand(())) < 0.5:
                k = int(torch.randint(0, self.size, ()))
                out.append(self.images[k].clone())
                self.images[k] = img
            else:
                out.append(img)
        return torch.stack(out)


class CycleGAN(nn.Module):
    """The CycleGAN family (background eq:full_objective_gan / eq:cycle_gan) between domains A and B.

    ``G_ab: A → B`` (here day → night), ``G_ba: B → A``, discriminators ``D_a``, ``D_b``, and an
    image pool per discriminator. Images in [-1, 1]. It owns its losses:
    :meth:`generator_objective` (what G minimises) and :meth:`discriminator_objective`.
    """

    def __init__(self, *, channels: int = 3, ngf: int = 64, ndf: int = 64, n_blocks: int = 9, d_layers: int = 3,
                 norm: Norm = "instance", gan_loss: str = "lsgan", lambda_cycle: float = 10.0,
                 lambda_identity: float = 0.5, pool_size: int = 50, pool_shape: tuple[int, int] = (256, 256)):
        super().__init__()
        self.G_ab = ResnetGenerator(channels, channels, ngf, n_blocks, norm=norm)
        self.G_ba = ResnetGenerator(channels, channels, ngf, n_blocks, norm=norm)
        self.D_a = PatchDiscriminator(channels, ndf, d_layers, norm=norm)
        self.D_b = PatchDiscriminator(channels, ndf, d_layers, norm=norm)
        self.pool_a = ImagePool(pool_size, (channels, *pool_shape))
        self.pool_b = ImagePool(pool_size, (channels, *pool_shape))
        self.gan_loss, self.lambda_cycle, self.lambda_identity = gan_loss, lambda_cycle, lambda_identity

    def generators(self) -> list[nn.Parameter]:
        return [*self.G_ab.parameters(), *self.G_ba.parameters()]

    def discriminators(self) -> list[nn.Parameter]:
        return [*self.D_a.parameters(), *self.D_b.parameters()]

    def set_discriminators_trainable(self, flag: bool) -> None:
        for p in self.discriminators():
            p.requires_grad_(flag)

    def generator_objective(self, real_a: torch.Tensor, real_b: torch.Tensor
                            ) -> tuple[torch.Tensor, dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Background eq:full_objective_gan, the generators' side of eq:cycle_gan (min over G, F):

        ``L_GAN(G_ab, D_b) + L_GAN(G_ba, D_a) + λ_cyc (|G_ba(G_ab(a)) − a|₁ + |G_ab(G_ba(b)) − b|₁)``
        plus CycleGAN's identity term ``λ_id · λ_cyc (|G_ab(b) − b|₁ + |G_ba(a) − a|₁)``
        (Zhu et al. 2017, sec. 5.2; off when ``lambda_identity = 0``).
        Returns (loss, logs, images) with images ``fake_a``, ``fake_b`` for :meth:`discriminator_objective`.
        """
        fake_b, fake_a = self.G_ab(real_a), self.G_ba(real_b)
        rec_a, rec_b = self.G_ba(fake_b), self.G_ab(fake_a)
        adv = generator_loss(self.D_b(fake_b), self.gan_loss) + generator_loss(self.D_a(fake_a), self.gan_loss)
        cyc = cycle_consistency_loss(real_a, rec_a) + cycle_consistency_loss(real_b, rec_b)
        loss = adv + self.lambda_cycle * cyc
        logs = {"g_adv": adv.detach(), "cycle": cyc.detach()}
        if self.lambda_identity > 0:
            idt = identity_loss(self.G_ab(real_b), real_b) + identity_loss(self.G_ba(real_a), real_a)
            loss = loss + self.lambda_identity * self.lambda_cycle * idt
            logs["identity"] = idt.detach()
        return loss, logs, {"fake_a": fake_a, "fake_b": fake_b}

    def discriminator_objective(self, real_a: torch.Tensor, real_b: torch.Tensor, fake_a: torch.Tensor,
                                fake_b: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The discriminators' side of eq:cycle_gan (max over D), each D on real images and on
        pooled fakes (detached); each term halved as in CycleGAN, slowing D relative to G."""
        d_b = discriminator_loss(self.D_b(real_b), self.D_b(self.pool_b.query(fake_b)), self.gan_loss)
        d_a = discriminator_loss(self.D_a(real_a), self.D_a(self.pool_a.query(fake_a)), self.gan_loss)
        loss = 0.5 * (d_a + d_b)
        return loss, {"d_a": d_a.detach(), "d_b": d_b.detach()}
