"""One exception root for the project; the CLI turns these into clean messages.

Each class carries the exit status the ``swarm`` command ends with (``exit_code``):
2 for bad input (a config, an option, a log or an output path), 1 for a fault at
run time (a run that fails, a state that goes non-finite, a log that cannot be
written).
"""


def shorten(text: str, limit: int = 80) -> str:
    """``text`` cut to at most ``limit`` characters for a message (``...`` marks a cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


class SwarmError(Exception):
    """Root of every error the project raises on purpose."""

    exit_code = 2


class ConfigError(SwarmError, ValueError):
    """A topology file or a --set override is invalid.

    ``problems`` holds one line per defect, each naming file, field, what was found
    and what was expected.
    """

    def __init__(self, problems: list[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


class LogError(SwarmError, ValueError):
    """An MCAP log cannot be read or lacks what a command needs."""


class ForeignLogError(LogError):
    """A readable MCAP log whose topic has other contents than a swarm log's (a file of
    another program, or one that reuses this project's names)."""


class OutputError(SwarmError, ValueError):
    """An output path cannot be used: no such directory, not writable, a directory, an
    input of the same command, or an existing file that --force does not allow to
    replace."""


class RunError(SwarmError, RuntimeError):
    """A run could not start or was stopped by a failure (a dead process, a timeout)."""

    exit_code = 1


class NonFiniteStateError(RunError):
    """A robot's pose became NaN or infinite: the run ends there (never "done")."""


class OutputWriteError(RunError):
    """An output could not be written or put in place at the end (a full disk, an I/O
    error, a file that appeared at the path meanwhile); what was written is kept under
    its partial name."""


class TransportError(SwarmError, RuntimeError):
    """A zenoh session could not be opened or used (no router, port in use, ...)."""

    exit_code = 1


class TransportSettingError(SwarmError, ValueError):
    """A zenoh setting, endpoint, key or run id is not acceptable."""


class SecretError(SwarmError, ValueError):
    """A run secret is missing, unreadable, malformed or readable by others."""


class RefusedError(SwarmError, RuntimeError):
    """The world refused this robot (wrong credentials, another process with its id, or a
    different config)."""
