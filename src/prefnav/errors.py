"""UsageError: bad input a person gave (a flag, a file, a folder), said in one line; the CLI prints it and exits 2."""


class UsageError(Exception):
    """A user-facing error: printed without a traceback, exit code 2 (`CliError` is this class)."""


CliError = UsageError  # the commands' name for it; library drivers (bench/) raise UsageError


class RunFolderError(ValueError):
    """A run folder is missing, corrupt, or does not match what was asked."""
