"""Evaluation following the published KITTI protocols (``docs/evaluation_protocol.md``) and a stereo
folder's own ground truth.

* :mod:`undemon.eval.metrics` — Eigen-split depth errors, crops, :class:`DepthMetrics` (torchmetrics);
* :mod:`undemon.eval.stereo` — KITTI 2015 stereo split: D1-all, :class:`StereoMetrics`;
* :mod:`undemon.eval.pose` — odometry: snippet ATE / RE, :class:`PoseMetrics`, trajectory files and plot;
* :mod:`undemon.eval.baseline` — the paper's "train set mean" row;
* :mod:`undemon.eval.published` — the paper's Tables 1-3 as data, with the settings they were measured at;
* :mod:`undemon.eval.protocol` — what every protocol shares: the DispNet pass, the job, the result, writers;
* :mod:`undemon.eval.protocols` — one module per protocol (eigen, kitti_stereo, odometry, stereo_folder);
* :mod:`undemon.eval.runner` — :func:`evaluate` (a protocol's result into files, without Hydra) and
  ``eval.py``'s job on its config.

Submodules are not imported here, so ``import undemon.eval.metrics`` (used by the training loop) does not
pull in the networks or the runner.
"""
