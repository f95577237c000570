"""What the strain limiting and the balance IK both read of a body and its settings: the cone
angle of each limit group, and the contact groups in use with their pin strengths."""

from __future__ import annotations

from .body import base_role

# Cone limit (degrees) of the second half of a limb bone split in two: it stays almost in line.
SEGMENT_CONE = 10.0


def cone_limits(settings) -> dict:
    """Degrees of the cone limit of each unit limit group."""
    return {
        "spine": settings.cone_spine,
        "neck": settings.cone_neck,
        "limb": settings.cone_limb,
        "extremity": settings.cone_extremity,
        "segment": SEGMENT_CONE,
    }


def chest_particle(body) -> int | None:
    """The top of the spine, where a shoulder belt crosses the chest: the tail of the last spine
    bone in the solver's order (None without a spine)."""
    spine = [int(b) for b in body.sim_bones if base_role(body.roles[b]) == "spine"]
    return int(body.tail_particle[spine[-1]]) if spine else None


def contact_groups(body, settings) -> list:
    """[(particles, pin strength)] of the hand and foot contact groups the settings turn on."""
    out = []
    for group, parts in body.contacts.items():
        role = base_role(group)
        if role == "hand" and settings.contact_hands:
            out.append((tuple(parts), settings.pin_hands))
        elif role == "foot" and settings.contact_feet:
            out.append((tuple(parts), settings.pin_feet))
    return out
