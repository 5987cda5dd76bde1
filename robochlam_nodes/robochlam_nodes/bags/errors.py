"""Typed errors of the bag layer (``robochlam_nodes.bags``)."""

from __future__ import annotations

from robochlam_nodes.errors import RobochlamError


class BagError(RobochlamError):
    """A bag that cannot be written, opened or read as asked."""


class BagNotFoundError(BagError):
    """The bag path does not exist or holds no rosbag2 bag."""


class BagFormatError(BagError):
    """The bag is malformed or truncated (bad metadata, missing or damaged storage file)."""


class BagNotClosedError(BagFormatError):
    """A bag cut short (recorder killed, power cut): ``robochlam repair`` rebuilds it."""


class BagDamagedError(BagFormatError):
    """A bag whose storage fails its checks (CRC, truncation) or disagrees with metadata.yaml."""


class BagWriteError(BagError):
    """Writing failed (target exists, topic not added, recorder closed)."""


class UnknownMessageTypeError(BagError):
    """A message type that the typestore does not know (no definition registered or embedded)."""


class UnknownTopicError(BagError):
    """A topic asked for that the bag does not hold."""


class EmptyTopicError(BagError):
    """A topic the bag declares but holds no message on."""
