"""Typed exceptions. Each says what failed and where."""

from __future__ import annotations


class QuadmracError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(QuadmracError):
    """A configuration file or value is invalid.

    ``path`` is the file (or ``<defaults>``/``<overrides>``), ``field`` the dotted key.
    """

    def __init__(self, path: str, field: str, message: str) -> None:
        self.path = path
        self.field = field
        self.message = message
        super().__init__(f"{path}: {field}: {message}")


class DesignError(QuadmracError):
    """The control design cannot be carried out (matching conditions unsolvable, ...)."""
