"""The FMU builder's error."""
from __future__ import annotations

__all__ = ["FmuBuildError"]


class FmuBuildError(RuntimeError):
    """A build could not be completed or produced an FMU that fails validation."""
