"""One error hierarchy; the CLI turns these into one clear line and a non-zero exit.

Exit status of every ``shellinfer`` command (README, "Command line"):

- 0: everything asked for was done;
- 1: the input was read but could not be used: no capsule found, a run that did not converge, a table
  queried outside its coverage (for a command given several files, the others' results are still
  written, and the failed ones are marked in them);
- 2: bad arguments or unreadable input (a missing, empty, corrupt or non-image file, an impossible
  value): fix the command line or the file;
- 130: interrupted (Ctrl-C or SIGTERM; a deflation keeps its checkpoint).

A command handling several inputs exits with the most severe status of any of them (2 over 1).
"""

#: The exit statuses above, named once.
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def reason_for(path, message: str) -> str:
    """An error message without its leading "PATH: " (a results table names the file already)."""
    prefix = f"{path}: "
    return message[len(prefix):] if message.startswith(prefix) else message


class ShellInferError(Exception):
    """Base class of every error shellinfer reports to a user."""

    exit_code = EXIT_FAILED


class InputError(ShellInferError):
    """Bad arguments or input files (exit status 2)."""

    exit_code = EXIT_BAD_INPUT


class MeasurementError(ShellInferError):
    """A readable image could not be measured (no capsule outline, ...)."""


class UnreadableImageError(MeasurementError):
    """An image file that is missing, empty, corrupt or not an image: bad input (exit status 2)."""

    exit_code = EXIT_BAD_INPUT


class ConvergenceError(ShellInferError):
    """A minimisation did not reach its stated tolerance."""

    def __init__(self, msg, *, gradient_norm=None, iterations=None):
        super().__init__(msg)
        self.gradient_norm = gradient_norm
        self.iterations = iterations


class TableError(ShellInferError):
    """A lookup table is missing, corrupt or queried outside its coverage."""


def sigterm_as_interrupt() -> None:
    """Make SIGTERM (``kill PID``, a batch system's or a session's end) raise KeyboardInterrupt,
    so that it ends a command like Ctrl-C: a deflation then saves its checkpoint and a sweep keeps
    what it stored. Needed also because a job started in the background of a non-interactive shell
    ignores SIGINT. Only the main thread may install a handler; elsewhere this does nothing."""
    import signal
    import threading

    def _raise(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)
