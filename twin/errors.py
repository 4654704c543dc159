"""Errors the user can act on (bad rig, scenario or parameter files)."""
from __future__ import annotations


class InputError(ValueError):
    """A file or argument the user gave is invalid.

    The message names the file, the key (dotted path) and the allowed range,
    so that the user can fix the input without reading code. It is raised
    before any computation starts.
    """

    def __init__(self, source: str, key: str, problem: str):
        self.source = source
        self.key = key
        self.problem = problem
        super().__init__(f"{source}: {key}: {problem}")
