"""Image encoders from timm, by name: trained from scratch by default, or from a local weights file.

Nothing is ever downloaded: ``weights`` is either None (random initialisation) or the path of a
file the user names — a state dict of the same timm architecture as ``.safetensors`` or a
``torch.save`` file (``.pth``/``.pt``/``.bin``), e.g. ImageNet weights of torchvision/timm, or the
encoder that ``python -m depthcast pretrain`` trains on the synthetic object crops. Classifier
heads in the file are ignored; every backbone tensor must be there. A first convolution with
another number of input channels (a pose network's 6) is adapted the way timm adapts it.
"""

from __future__ import annotations

from pathlib import Path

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
    """``timm.create_model(name, features_only=True)``: images ``(B, C, H, W)`` in [0, 1] -> feature list.

    ``channels[i]`` and ``reductions[i]`` describe output ``i`` (strides 2, 4, 8, 16, 32 for a
    ResNet). ``in_chans`` is 6 for a pose network fed a frame pair.
    """

    def __init__(self, name: str, in_chans: int = 3, weights: str | Path | None = None):
        super().__init__()
        if name not in timm.list_models():
            raise EncoderError(f"encoder {name!r} is not a timm model (see timm.list_models())")
        self.net = timm.create_model(name, pretrained=False, features_only=True, in_chans=in_chans)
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
        return self.net((x - INPUT_MEAN) / INPUT_STD)
