"""selftof: dense metric depth from an RGB camera and an 8x8 ToF sensor.

The library is a one-way stack of layers (see docs/architecture.md). Importing the top-level package
stays cheap: it pulls in neither torch nor rerun.
"""

from selftof._version import __version__
from selftof.errors import SelftofError, UsageError

__all__ = ["SelftofError", "UsageError", "__version__"]
