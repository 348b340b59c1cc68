"""The names ``bag/loopdata.py`` still imports from here; the codecs live in
:mod:`clid_ros.wire` (remove this module once loopdata imports ``clid_ros.wire`` itself)."""

from __future__ import annotations

from ..wire import JointStateDecoder as JointStatePositions
from ..wire import decode_string as string_msg

__all__ = ["JointStatePositions", "string_msg"]
