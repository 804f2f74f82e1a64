"""The FMU builder's error."""
from __future__ import annotations

from ..errors import RunError

__all__ = ["FmuBuildError"]


class FmuBuildError(RunError):
    """A build could not be completed or produced an FMU that fails validation."""
