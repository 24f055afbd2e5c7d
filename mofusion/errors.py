"""Project exceptions. Every user-facing failure is a :class:`MoFusionError`."""

from __future__ import annotations


class MoFusionError(Exception):
    """Base class of all MoFusion errors."""


class BvhError(MoFusionError):
    """A malformed BVH file. The message names the file and, where known, the line."""

    def __init__(self, path: str, line: int | None, message: str):
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class SkeletonError(MoFusionError):
    """A skeleton that an operation cannot handle (bad topology, missing joints...)."""


class RetargetError(MoFusionError):
    """Retargeting could not map a skeleton onto the canonical one."""


class DataError(MoFusionError):
    """Bad data or data configuration; the message names the path or key."""


class ConfigError(MoFusionError):
    """A bad experiment configuration; the message names the key and lists the valid ones."""
