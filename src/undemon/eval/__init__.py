"""Evaluation following the published KITTI protocols (``docs/evaluation_protocol.md``).

* :mod:`undemon.eval.metrics` — Eigen-split depth errors, crops, :class:`DepthMetrics` (torchmetrics);
* :mod:`undemon.eval.stereo` — KITTI 2015 stereo split: D1-all, :class:`StereoMetrics`;
* :mod:`undemon.eval.pose` — odometry: snippet ATE / RE, :class:`PoseMetrics`, trajectory files and plot;
* :mod:`undemon.eval.baseline` — the paper's "train set mean" row;
* :mod:`undemon.eval.published` — the paper's Tables 1-3 as data;
* :mod:`undemon.eval.runner` — :func:`evaluate`: model pass + metrics + output files, without Hydra.

Submodules are not imported here, so ``import undemon.eval.metrics`` (used by the training loop) does not
pull in the networks or the runner.
"""
