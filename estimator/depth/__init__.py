"""masslift.estimator.depth: the paper's monocular depth estimator (GLPDepth on transformers' GLPN).

Modules, in the order data flows through them:

- ``config``: ``DepthConfig`` and the ``cpu`` (MiT-b0) / ``paper`` (MiT-b4) presets.
- ``targets``: metric depth, or depth / bbox_diag_m (normalized) and the way back to metres.
- ``data``: the crop window (mask square or full frame), resized views, the crop's K, flips.
- ``model``: ``DepthModel`` (``forward(rgb, target, valid) -> (depth, loss)``, SILog loss),
  ``load_pretrained`` (``--init``); ``checkpoint``: run files.
- ``train``, ``metrics`` (Table I's metrics), ``evaluate``, ``predict`` (RGB images to uint16
  mm depth PNGs), ``cli`` (``masslift depth train | eval | predict``).
"""
