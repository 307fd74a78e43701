"""UsageError: bad input a person gave (a flag, a file, a folder), said in one line; the CLI prints it and exits 2."""

import errno


class UsageError(Exception):
    """A user-facing error: printed without a traceback, exit code 2 (`CliError` is this class)."""


CliError = UsageError  # the commands' name for it; library drivers (bench/) raise UsageError


class RunFolderError(ValueError):
    """A run folder is missing, corrupt, or does not match what was asked."""


DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT})  # no space left on the device, or the user's quota spent


def disk_full(exc: BaseException | None) -> OSError | None:
    """The OSError of a full disk (ENOSPC) or a spent quota (EDQUOT) behind exc (itself, its cause or context), else
    None: writes fail, what was written before stands (the logs roll back a failed append: it is not recorded)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in DISK_FULL:
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def disk_full_message(exc: OSError) -> str:
    """One line for a person: the disk is full, the failed write was not recorded, and what to do."""
    where = f" writing {exc.filename}" if exc.filename else ""
    return (f"disk full ({exc.strerror or exc}{where}): nothing more was recorded (what was saved before stands); "
            "free space and run the command again")
