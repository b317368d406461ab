"""Errors that fibrewrap raises for bad input, caught by the CLI as one line and exit code 2."""


class InputError(ValueError):
    """Bad user input: a file, a field or a value that is not what was expected.

    The message is one line that names the file (where there is one), the field
    and what was expected, e.g. ``scene.toml: fibre[2].radius: expected a number > 0, got -1``.
    The ``fibrewrap`` command prints it and exits with code 2, without a traceback.
    """


class EnvError(RuntimeError):
    """The environment stops a run: a full disk, a permission, a results folder in use.

    The message is one line naming the path and what is wrong.  The ``fibrewrap``
    command prints it and exits with code 3, without a traceback.
    """
