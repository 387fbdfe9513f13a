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
