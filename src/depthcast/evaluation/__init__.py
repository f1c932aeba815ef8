"""Evaluation of trained models against the test splits (DESIGN §5).

- :mod:`depthcast.evaluation.depth`: the one depth-evaluation entry point of every chapter
  (``python -m depthcast evaluate``), KITTI Eigen test split, all / static / dynamic /
  per-category mean / distance ranges.
- :mod:`depthcast.evaluation.references`: predictors that need no training (train-set mean),
  fitted by ``python -m depthcast reference NAME`` and evaluated through the same entry point.
"""
