"""Exceptions raised by forearm-sim.

Domain errors subclass built-in exceptions so that callers can catch them generically,
as dm_control's ``PhysicsError`` subclasses ``RuntimeError``.
"""


class MuscleStateError(RuntimeError):
    """The muscle integrator met a state it cannot advance (non-finite or unsolvable).

    The message carries the state (activation, CC length, inputs, time step) so that
    the failing step can be reproduced.
    """


class InputFileError(ValueError):
    """A user-supplied file is malformed. The message names the file, line and column."""

    def __init__(self, path, message, *, line=None, column=None):
        where = str(path)
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!r}"
        super().__init__(f"{where}: {message}")
        self.path = path
        self.line = line
        self.column = column


class MujocoWarningError(RuntimeError):
    """MuJoCo raised a warning during a run (instability, bad qacc, ...): the state cannot
    be trusted (MuJoCo may have reset it). The message names the model, time and warning.
    """


class OutputFolderError(ValueError):
    """An output folder cannot be written safely (in use, or holding files the tool did
    not write). The message names the folder."""


class ParameterError(ValueError):
    """An argument is out of range or inconsistent with another.

    The message names the culprits in library terms (the parameter names in
    ``parameters``); a front end with other names for them (the CLI's flags) renames
    them with :meth:`renamed`.
    """

    def __init__(self, message: str, *parameters: str):
        super().__init__(message)
        self.message = message
        self.parameters = parameters

    def renamed(self, names) -> str:
        """The message with each of :attr:`parameters` found in ``names`` (parameter name
        -> front-end name) replaced by its front-end name."""
        import re

        text = self.message
        for p in self.parameters:
            if p in names:
                text = re.sub(rf"(?<![\w-]){re.escape(p)}(?![\w-])", names[p], text)
        return text
