"""The self-supervised depth kit: what every depth chapter (4, 5, 6) composes.

Each model family owns its forward pass (its ``nn.Module``, in :mod:`depthcast.models`) and its
loss: a :class:`~depthcast.depthkit.common.FamilyLoss` registered for the model class, found by
:func:`~depthcast.depthkit.common.family_loss` from the model alone, so an experiment never
switches on a model's name. Modules (imported one by one, so that a DVC stage depends only on
the families it trains):

- :mod:`.common`: ``autocast`` (bf16 for the networks, fp32 geometry), ``Objective`` (snippet
  layout, objective options, warm-ups), ``FamilyLoss`` and the family registry;
- :mod:`.monodepth`: ``MonocularDepthPose`` (Monodepth2-style depth + pose) and its loss;
- :mod:`.instances`: ``Instances`` of a batch (renderer ids or a segmenter's masks);
- :mod:`.instance`: the losses of ``InstanceDepthModel`` (thesis ch4, ours / A1-A7) and
  ``InstaDMModel``;
- :mod:`.manydepth`: the loss and the multi-frame predictor of ``ManyDepthModel``;
- :mod:`.validation`: ``TrainValidation`` (AbsRel during training) and ``depth_predictor``.

The multi-target objective is :func:`depthcast.losses.reprojection.multi_target_loss`, the EMA
of the weights ``fit(..., ema_decay=...)`` (:mod:`depthcast.training.loop`), context and stereo
snippets :class:`depthcast.data.sequences.SnippetSpec`, ATE :mod:`depthcast.metrics.pose`.
"""
