"""The evaluation protocols, one module each: :mod:`.eigen`, :mod:`.kitti_stereo`, :mod:`.odometry`,
:mod:`.stereo_folder`. Each holds a :class:`~undemon.eval.protocol.Protocol` for its schema of
:data:`undemon.config.PROTOCOLS`."""

from __future__ import annotations

from undemon.eval.protocol import Protocol
from undemon.eval.protocols.eigen import EIGEN
from undemon.eval.protocols.kitti_stereo import KITTI_STEREO
from undemon.eval.protocols.odometry import ODOMETRY
from undemon.eval.protocols.stereo_folder import STEREO_FOLDER

#: The protocol of each schema.
BY_SCHEMA: dict[type, Protocol] = {p.settings: p for p in (EIGEN, KITTI_STEREO, ODOMETRY, STEREO_FOLDER)}


def protocol_for(settings: object) -> Protocol:
    """The protocol whose schema ``settings`` is an instance of."""
    return BY_SCHEMA[type(settings)]
