"""Ridealong's solver: pure numpy, no Blender. See METHOD.md for what it computes."""

from .body import ROLES, Body
from .collide import Collider
from .errors import BodyError, InputError, RidealongError, SettingsError
from .settings import PRESETS, Settings, preset
from .timeline import FrameInputs, Result, simulate

__all__ = [
    "Body",
    "ROLES",
    "Settings",
    "PRESETS",
    "preset",
    "FrameInputs",
    "Collider",
    "Result",
    "simulate",
    "RidealongError",
    "SettingsError",
    "BodyError",
    "InputError",
]
