"""The one shape of every pipeline error: a message that says what to fix, a stable snake_case ``code`` and
``details`` for an API error body."""

from __future__ import annotations


class PipelineError(ValueError):
    """Base of the pipeline's input errors; each subclass names its ``default_code``."""

    default_code = "invalid_input"

    def __init__(self, message: str, code: str | None = None, details: dict | None = None) -> None:
        super().__init__(message)
        self.code = code or self.default_code
        self.details = details or {}
