"""What a run raises when it cannot go on, in a module of its own so that the command line
catches it without loading the kernels."""


class RunError(RuntimeError):
    """A run that could not be completed (CFL violated, non-finite state)."""
