"""A bone's turn about its own axis (its twist), measured against the authored pose (issue 43):
what the tests, scripts/twist_table.py and the solver cases read. Numpy only.

The twist of a baked bone is the swing-twist split, about the bone's own Y axis, of its rotation
relative to the authored one (authored^-1 baked, both world or both in the vehicle's frame: the
vehicle cancels): the turn about Y that is left once the shortest arc has taken the authored Y to
the baked Y. A bone that only swings has none, whatever its parents do.
"""

from __future__ import annotations

import numpy as np

# The bone groups of the table, by base role.
GROUPS = {
    "clavicles": ("clavicle",),
    "spine": ("pelvis", "spine"),
    "neck and head": ("neck", "head"),
    "limbs": ("upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe"),
}


def _unit_columns(r):
    return r / np.linalg.norm(r, axis=-2, keepdims=True)


def twist_degrees(authored, baked) -> np.ndarray:
    """(...,) the twist (degrees, -180 to 180) of rotations `baked` against `authored`, both
    (..., 3, 3) (or 4 x 4: the 3 x 3 part is read, scale taken out)."""
    a = _unit_columns(np.asarray(authored, float)[..., :3, :3])
    b = _unit_columns(np.asarray(baked, float)[..., :3, :3])
    d = np.swapaxes(a, -1, -2) @ b  # the turn in the authored bone's own frame
    # Swing-twist about Y: the quaternion's w and y give the twist, 2 atan2(y, w).
    w = 0.5 * np.sqrt(np.maximum(1.0 + d[..., 0, 0] + d[..., 1, 1] + d[..., 2, 2], 0.0))
    # 4 w y = d02 - d20 holds for every rotation; with w near 0 take y from the diagonal.
    y4 = d[..., 0, 2] - d[..., 2, 0]
    y = np.where(
        w > 1e-6,
        y4 / np.maximum(4.0 * w, 1e-300),
        0.5 * np.sqrt(np.maximum(1.0 - d[..., 0, 0] + d[..., 1, 1] - d[..., 2, 2], 0.0)),
    )
    return np.degrees(2.0 * np.arctan2(y, w))  # w >= 0: within -180..180


def wrapped(angle):
    """Degrees wrapped to -180..180."""
    return (np.asarray(angle, float) + 180.0) % 360.0 - 180.0


def figures(authored, baked, roles):
    """Per group of GROUPS: (largest |twist|, its bone index, largest change of the twist in one
    frame, its bone index), from authored and baked rotations (F, B, 3, 3) of the bones whose
    base roles are `roles` (B,)."""
    tw = wrapped(twist_degrees(authored, baked))
    step = np.abs(wrapped(np.diff(tw, axis=0))) if len(tw) > 1 else np.zeros((1,) + tw.shape[1:])
    out = {}
    for group, members in GROUPS.items():
        cols = [i for i, r in enumerate(roles) if r in members]
        if not cols:
            continue
        big = np.abs(tw[:, cols]).max(axis=0)
        jump = step[:, cols].max(axis=0)
        out[group] = (float(big.max()), cols[int(np.argmax(big))], float(jump.max()), cols[int(np.argmax(jump))])
    return out
