"""irb6-hil: a hardware-in-the-loop daemon for model reference adaptive impedance control."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("irb6-hil")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
