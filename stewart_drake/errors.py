"""Errors raised for a user's mistake: one clear line, naming the field, value and range."""

from __future__ import annotations


class ConfigurationError(ValueError):
    """A parameter, scenario field or input is outside what the model accepts.

    The message names the field, the value given and the allowed range, so the CLI can
    print it as a single line and exit non-zero before any simulation starts.
    """


def require(condition: bool, field: str, value, allowed: str) -> None:
    """Raise :class:`ConfigurationError` unless ``condition`` holds."""
    if not condition:
        raise ConfigurationError(f"{field} = {value!r} is invalid: allowed {allowed}")
