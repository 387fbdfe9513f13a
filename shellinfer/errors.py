"""One error hierarchy; the CLI turns these into one clear line and a non-zero exit."""


class ShellInferError(Exception):
    """Base class of every error shellinfer reports to a user."""

    exit_code = 1


class InputError(ShellInferError):
    """Bad arguments or input files (exit status 2)."""

    exit_code = 2


class MeasurementError(ShellInferError):
    """An image could not be measured (no capsule outline, unreadable file, ...)."""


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
