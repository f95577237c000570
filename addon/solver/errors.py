"""The solver's exception types. Every message names the field, bone or input at fault."""


class RidealongError(Exception):
    """Base of every error the solver raises on bad input."""


class SettingsError(RidealongError, ValueError):
    """A settings field has an invalid value, or a preset or field name is unknown."""


class BodyError(RidealongError, ValueError):
    """The rest skeleton cannot be simulated (empty, bad parent, zero-length bone...)."""


class InputError(RidealongError, ValueError):
    """Per-frame input arrays have the wrong shape or non-finite values."""
