"""undemon: UnDEMoN 2.0 (DispNet + DISNet + PoseNet) on PyTorch Lightning and Hydra."""

__version__ = "0.1.0"
