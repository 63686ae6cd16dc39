"""The package's error types, its bottom layer: what bad user input raises.

:class:`UserInputError` is what every check of user input raises (a spec, scene, task, dataset,
policy or agent file, a CLI argument, an env option): its message is one line that starts with the
bad field or file. The command line turns it (and ``OSError`` on paths) into ``uvms-gym: error:``
and exit status 2; anything else is a bug and keeps its traceback. It subclasses ``ValueError``,
so code that catches ``ValueError`` keeps working.
"""

from __future__ import annotations

__all__ = ["UserInputError"]


class UserInputError(ValueError):
    """Bad user input; the message names the field or file."""
