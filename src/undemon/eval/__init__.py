"""Evaluation following the published KITTI protocols (see ``shared/reference/evaluation_protocol.md``).

* :mod:`undemon.eval.depth` — Eigen split: Velodyne ground truth, crops, :class:`DepthMetrics`;
* :mod:`undemon.eval.stereo` — KITTI 2015 stereo split: D1-all, :class:`StereoMetrics`;
* :mod:`undemon.eval.pose` — odometry: snippet ATE / RE, :class:`PoseMetrics`, trajectory files and plot;
* :mod:`undemon.eval.published` — the paper's Tables 1-3 as data, and markdown comparison tables;
* :mod:`undemon.eval.runner` — :func:`evaluate`: model pass + metrics + output files, without Hydra.

Submodules are not imported here, so ``import undemon.eval.depth`` (used by the data readers and the
training loop) does not pull in the networks or the runner.
"""
