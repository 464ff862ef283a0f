"""The three UnDEMoN 2.0 networks (paper appendix): DispNet, DISNet and PoseNet."""

from undemon.nets.disnet import DISNet, stereo_sample
from undemon.nets.dispnet import DispNet
from undemon.nets.posenet import PoseNet

__all__ = ["DISNet", "DispNet", "PoseNet", "stereo_sample"]
