"""The shared, generic training loop (DESIGN §2, §8): DDP-aware, atomic checkpoints and resume,
dvclive curves, tqdm progress. Model families own their forward pass and loss; see :func:`fit`."""

from .checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    capture_rng,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
    seed_everything,
    state_dict_sha256,
)
from .distributed import DistInfo, all_reduce_mean, choose_device, local_batch_size, setup, teardown
from .loop import METRICS_NAME, RAW_WEIGHTS_NAME, WEIGHTS_NAME, NonFiniteLossError, fit, to_device

__all__ = [
    "CHECKPOINT_NAME",
    "METRICS_NAME",
    "RAW_WEIGHTS_NAME",
    "WEIGHTS_NAME",
    "CheckpointError",
    "DistInfo",
    "NonFiniteLossError",
    "all_reduce_mean",
    "capture_rng",
    "choose_device",
    "fit",
    "load_checkpoint",
    "local_batch_size",
    "restore_rng",
    "save_checkpoint",
    "seed_everything",
    "setup",
    "state_dict_sha256",
    "teardown",
    "to_device",
]
