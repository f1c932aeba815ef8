"""The depth kit (issue 14): each family's loss is registered with its model and found from the model
alone; warm-up schedules; the training curve with context frames. (Bit-identity of the moved
chapter-4 trainings: see the issue note; the kill -9 resume with EMA: tests/test_training.py.)
"""

import pytest
import torch

from depthcast.data.sequences import CH4, CH6
from depthcast.depthkit.common import FamilyLoss, Objective, family_loss
from depthcast.losses.reprojection import ObjectiveOptions

torch.set_num_threads(1)


# ---------------------------------------------------------------------------- the family registry
def test_every_family_finds_its_registered_loss():
    import depthcast.depthkit.instance  # noqa: F401  (registration by import)
    import depthcast.depthkit.manydepth  # noqa: F401
    from depthcast.depthkit.instance import InstaDMLoss, InstanceDepthLoss
    from depthcast.depthkit.manydepth import ManyDepthLoss
    from depthcast.depthkit.monodepth import MonocularLoss
    from depthcast.models.insta_dm import InstaDMModel
    from depthcast.models.instance_depth import InstanceDepthModel
    from depthcast.models.manydepth import ManyDepthModel

    objective = Objective(CH4, ObjectiveOptions(), automask_warmup=2)
    for model_cls, loss_cls in ((InstanceDepthModel, InstanceDepthLoss), (InstaDMModel, InstaDMLoss),
                                (ManyDepthModel, ManyDepthLoss)):
        model = model_cls.__new__(model_cls)    # the lookup needs only the type
        torch.nn.Module.__init__(model)
        loss = family_loss(model, objective)
        assert type(loss) is loss_cls and loss.uses_instances == (loss_cls is not ManyDepthLoss)
    assert MonocularLoss.family.__name__ == "MonocularDepthPose"
    with pytest.raises(TypeError, match="no loss registered for Linear"):
        family_loss(torch.nn.Linear(2, 2), objective)
    loss = FamilyLoss(objective)
    loss.at_step(1)
    assert loss.options().automask is False
    loss.at_step(2)
    assert loss.options().automask is True


def test_single_target_layout_and_refusal_of_several_targets():
    assert Objective(CH4).single_target() == (0, 1, [0, 2], (True, False))
    with pytest.raises(ValueError, match="multi_target_loss"):
        Objective(CH6).single_target()


# ------------------------------------------------- rendered tiny KITTI: stereo and context frames
@pytest.fixture(scope="module")
def tiny_kitti(tmp_path_factory):
    from depthcast.config import SynthKittiConfig, preset
    from depthcast.data.synth.datasets import render_kitti

    root = tmp_path_factory.mktemp("kitti")
    render_kitti(SynthKittiConfig(height=48, width=160, train_drives=1, test_drives=1, frames=16, test_every=4,
                                  texture_detail=1.0, stop_drives=0), root, seed=5, workers=1)
    p = preset("smoke")
    return p.model_copy(update=dict(data=p.data.model_copy(update=dict(kitti_root=str(root)))))


def test_context_frames_reach_the_training_validation(tiny_kitti):
    from depthcast.depthkit.validation import TrainValidation

    p = tiny_kitti
    context = (-3, -2, -1, 0)
    single, multi = TrainValidation(p, n_images=4), TrainValidation(p, n_images=4, input_offsets=context)
    assert multi.images and all(img.shape == (4, 3, p.data.height, p.data.width) for img in multi.images)
    assert single.images[0].shape[0] == 1
    seen = []

    def predict(frames):
        seen.append(frames.shape)
        return torch.ones(frames.shape[0], 1, *frames.shape[-2:])

    multi.score(predict)
    assert seen[0][1] == 4
