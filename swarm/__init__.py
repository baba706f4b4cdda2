"""Swarm emulator for distributed formation control of unicycle robots."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("swarm-emulator")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"
