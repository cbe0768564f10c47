"""Errors for bad input: each names the file and the field."""
from __future__ import annotations

from dataclasses import dataclass


class DatasetError(ValueError):
    """A dataset input is invalid: ``file`` and ``field`` say where, ``message`` what."""

    def __init__(self, file: str, field: str, message: str):
        self.file, self.field, self.message = str(file), field, message
        super().__init__(f"{self.file}: {field}: {message}")


@dataclass
class Skip:
    """One sample a lenient load skipped, and why."""

    file: str
    field: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.message}"
