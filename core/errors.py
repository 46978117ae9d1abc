"""The one error type of configuration data, below every module that raises it.

:class:`ConfigError` is raised by the schema (:mod:`core.config`), the fuzzy specs'
validator (:mod:`core.fuzzy_spec`), the TOML files (:mod:`core.tomlfile`) and everything
that reads them; it lives here so that none of those has to import another to raise it.
``core.config`` re-exports it, and that is where callers import it from.
"""

from __future__ import annotations

__all__ = ["ConfigError"]


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range; ``key`` names it."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key}: {message}" if key else message)
        self.key = key
        self.message = message

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str]]:
        # picklable, so an error in a worker process reaches the caller as itself
        return (type(self), (self.key, self.message))
