"""Image encoders from timm, by name: trained from scratch by default, or from a local weights file.

Nothing is ever downloaded: ``weights`` is either None (random initialisation) or the path of a
file the user names — a state dict of the same timm architecture as ``.safetensors`` or a
``torch.save`` file (``.pth``/``.pt``/``.bin``), e.g. ImageNet weights of torchvision/timm, or the
encoder that ``python -m depthcast pretrain`` trains on the synthetic object crops. Classifier
heads in the file are ignored; every backbone tensor must be there. A first convolution with
another number of input channels (a pose network's 6) is adapted the way timm adapts it.

Convolutional backbones (ResNet, EfficientNet) and hierarchical vision transformers (Swin, thesis
ch6) are served alike: a transformer's channels-last (NHWC) feature maps are permuted to NCHW, and
it is built for an explicit ``img_size`` (its windows and position tables depend on it).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import timm
import torch
from timm.models import adapt_input_conv
from torch import nn

from depthcast.errors import UserError

# The input normalisation of the self-supervised depth literature (monodepth2): (x - 0.45) / 0.225.
INPUT_MEAN = 0.45
INPUT_STD = 0.225


class EncoderError(UserError, ValueError):
    pass


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Tensors of a local weights file (safetensors, or a torch.save file loaded with weights_only)."""
    path = Path(path)
    if not path.is_file():
        raise EncoderError(f"encoder weights {path} not found (weights are only read from local files)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    state = torch.load(path, map_location="cpu", weights_only=True)
    for key in ("state_dict", "model"):  # common checkpoint wrappers
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise EncoderError(f"{path}: not a state dict")
    return state


class Encoder(nn.Module):
    """``timm.create_model(name, features_only=True)``: images ``(B, C, H, W)`` in [0, 1] -> NCHW feature list.

    ``channels[i]`` and ``reductions[i]`` describe output ``i`` (strides 2, 4, 8, 16, 32 for a
    ResNet; 4, 8, 16, 32 for a Swin). ``in_chans`` is 6 for a pose network fed a frame pair.
    ``img_size`` ``(H, W)``: the input size a transformer backbone is built for (required for
    one, e.g. ``swin_tiny_patch4_window7_224`` at 192x640; only for architectures that take
    one, a ResNet does not). ``options``: further keyword arguments of the timm architecture (e.g. a small Swin's
    ``embed_dim``, ``depths``, ``num_heads``, ``window_size``).
    """

    def __init__(self, name: str, in_chans: int = 3, weights: str | Path | None = None,
                 img_size: tuple[int, int] | None = None, options: Mapping[str, Any] | None = None):
        super().__init__()
        if name not in timm.list_models():
            raise EncoderError(f"encoder {name!r} is not a timm model (see timm.list_models())")
        kwargs = dict(options or {})
        if img_size is not None:
            kwargs["img_size"] = tuple(int(v) for v in img_size)
        try:
            self.net = timm.create_model(name, pretrained=False, features_only=True, in_chans=in_chans, **kwargs)
        except TypeError as err:   # an option the architecture does not take
            raise EncoderError(f"encoder {name!r}: {err}") from None
        fmt = getattr(self.net, "output_fmt", "NCHW")
        self.channels_last = getattr(fmt, "value", fmt) == "NHWC"
        if self.channels_last and img_size is None:
            raise EncoderError(f"encoder {name!r} is a transformer backbone: give its img_size (H, W)")
        if weights is not None:
            self._load(Path(weights), in_chans)
        self.channels = tuple(self.net.feature_info.channels())
        self.reductions = tuple(self.net.feature_info.reduction())

    def _load(self, path: Path, in_chans: int) -> None:
        own = self.net.state_dict()
        given = read_state_dict(path)
        missing = [k for k in own if k not in given]
        if missing:
            raise EncoderError(f"{path}: {len(missing)} tensors of the encoder are missing (e.g. {missing[0]!r}); "
                               f"is it a {type(self.net).__name__} of the same architecture?")
        state = {}
        for key, mine in own.items():
            value = given[key]
            if value.shape != mine.shape and value.ndim == 4 and value.shape[0] == mine.shape[0] \
                    and value.shape[2:] == mine.shape[2:]:
                value = adapt_input_conv(in_chans, value)  # e.g. RGB weights for a 6-channel frame pair
            if value.shape != mine.shape:
                raise EncoderError(f"{path}: {key} has shape {tuple(value.shape)}, the encoder needs {tuple(mine.shape)}")
            state[key] = value
        self.net.load_state_dict(state)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        features = self.net((x - INPUT_MEAN) / INPUT_STD)
        if self.channels_last:  # timm's transformers give (B, H, W, C)
            features = [f.permute(0, 3, 1, 2).contiguous() for f in features]
        return features
