"""Swarm emulator for distributed formation control of unicycle robots."""

# A literal, not importlib.metadata: reading package metadata costs ~5 MB and 20 ms in
# every robot process. pyproject.toml takes the version from here.
__version__ = "0.1.0"
