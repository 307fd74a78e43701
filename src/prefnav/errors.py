"""UsageError: bad input a person gave (a flag, a file, a folder), said in one line; the CLI prints it and exits 2."""


class UsageError(Exception):
    """A user-facing error: printed without a traceback, exit code 2 (`cli.CliError` is this class)."""
