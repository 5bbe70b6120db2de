"""masslift.estimator: the paper's RGB-D mass estimators (five variants), training and inference.

Modules, in the order data flows through them:

- ``preprocess`` / ``pointcloud`` / ``augment``: one view to model inputs (square crop + resize,
  back-projected, sampled, centred point cloud; joint flips and colour jitter in training).
- ``rgb`` (DenseNet-121), ``pointnet``, ``dgcnn``, ``point_transformer``, ``foldingnet``,
  ``heads`` (density x volume) and ``model`` (a variant assembled; ``forward -> (output, loss)``);
  ``pointops`` holds kNN, farthest-point sampling and Chamfer distance in plain torch.
- ``config`` (frozen dataclasses, ``paper`` / ``cpu`` presets), ``data`` (view cache, batches),
  ``train`` / ``loop`` / ``distributed`` (single process or torchrun DDP), ``checkpoint``.
- ``metrics`` (ALDE, APE, MnRE, q, median ALDE, r2), ``evaluate``, ``density_fit``.
- ``inference.MassEstimator``: ``from_checkpoint(path).predict(rgb, depth_m, K, mask)``.
- ``cli``: ``masslift train | eval | fit-density`` and ``masslift bench infer | train``.
"""

from masslift.native import load_triton_with_its_own_llvm

# Before any submodule imports torchvision: a renderer may already have made a GL context.
load_triton_with_its_own_llvm()
