"""One error root for everything tt3d refuses; the CLI maps the subclasses to exit codes."""


class TT3DError(Exception):
    """Root of every error tt3d raises on purpose. ``str(err)`` is one line for the user."""

    exit_code = 1


class InputError(TT3DError):
    """A file or its content cannot be used (missing, malformed, unsupported). Exit code 1."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputError(TT3DError):
    """An output cannot be written (exists without --force, folder missing, disk full). Exit 1."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ParameterError(TT3DError):
    """A parameter value is out of its allowed range or set. Exit code 2 (usage)."""

    exit_code = 2
