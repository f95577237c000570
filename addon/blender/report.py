"""The bake's report: what was baked, how, in how long, and what to look at (its warnings)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from .. import version


@dataclass
class BakeReport:
    armature: str
    vehicle: str
    vehicle_bone: str
    action: str
    frame_start: int
    frame_end: int
    frames: int
    bones_keyed: int
    family: str
    mapping_decided: str
    roles: dict
    missing_roles: list
    warnings: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    followers: list = field(default_factory=list)
    muted: list = field(default_factory=list)
    colliders: list = field(default_factory=list)  # "name: kind" of every collider
    loop: dict | None = None  # a loop's cycles simulated, the one that settled, the seam (mm)
    # Keyed holds: per hand and foot, the frame ranges [first, last] where it is held.
    holds: dict = field(default_factory=dict)
    onto: str = "deform"  # where the keys went: "controls" or "deform"
    onto_why: str = ""  # why (asked for, or what made the choice)
    controls_error_mm: float | None = None  # onto controls: the farthest a deform joint is from the simulation
    # A standing rider's steps: each foot's swing (its role and bone, first and last frame, length m).
    steps: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The report as JSON-ready data, with the version of Ridealong that baked it."""
        return {"ridealong_version": version(), **asdict(self)}


CACHED = "written from the live preview's simulation (the same keys a fresh bake gives)"


def build(job, solution, written, start, end, seconds, from_cache=False) -> BakeReport:
    """The report of one rider's bake: its job (job.Job), the Solution written, and what was
    written: (action, bones keyed, the constraints muted as "bone<tab>constraint")."""
    action, bones_keyed, constrained = written
    mapping, result = job.mapping, solution.result
    warnings = list(result.warnings)
    if solution.vehicle_warning:
        warnings.insert(0, solution.vehicle_warning)
    if from_cache:
        warnings.append(CACHED)
    if mapping.missing:
        warnings.insert(0, "roles not found: " + ", ".join(mapping.missing) + " (map them by hand if the rig has them)")
    if constrained:
        bones = {c.split("\t")[0] for c in constrained}
        shown = ", ".join(c.replace("\t", ": ") for c in constrained[:6])
        more = f" and {len(constrained) - 6} more (the report lists them)" if len(constrained) > 6 else ""
        warnings.append(
            f"{len(constrained)} constraints on {len(bones)} baked bones were muted (their "
            f"effect is baked in; Revert unmutes them): {shown}{more}"
        )
    if job.unfollowed:
        warnings.append(
            "these deform bones follow the authored pose, not the simulated one, because they do "
            "not inherit their parent's rotation or scale: " + ", ".join(job.unfollowed[:8])
        )
    held = {g: [[start + a, start + b] for a, b in r] for g, r in (getattr(result, "held", None) or {}).items()}
    steps = [
        {
            "foot": g,
            "bone": (mapping.found.get(g) or [""])[0],
            "frames": [start + a, start + b],
            "length_m": round(float(length), 4),
        }
        for g, a, b, length in (getattr(result, "steps", None) or ())
    ]
    drivers = transform_drivers(job.armature, job.keyed_names())
    if drivers:
        warnings.append("drivers override the baked keys of: " + ", ".join(drivers))
    return BakeReport(
        armature=job.armature.name,
        vehicle=job.vehicle.name,
        vehicle_bone=job.vehicle_bone or "",
        action=action.name,
        frame_start=start,
        frame_end=end,
        frames=end - start + 1,
        bones_keyed=bones_keyed,
        family=mapping.family,
        mapping_decided=mapping.decided,
        roles={r: list(b) for r, b in mapping.found.items()},
        missing_roles=list(mapping.missing),
        warnings=warnings,
        seconds=seconds,
        solver={k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in result.stats.as_dict().items()},
        followers=list(job.followers),
        muted=[c.replace("\t", ": ") for c in constrained],
        colliders=[f"{o.name}: {shape}" for o, shape, _lo, _hi in job.fitted],
        holds=held,
        steps=steps,
        onto=job.onto,
        onto_why=job.onto_why,
        controls_error_mm=None
        if getattr(solution, "controls_error", None) is None
        else round(1000 * float(solution.controls_error), 4),
        loop=None
        if solution.loop is None
        else {
            "cycles": solution.loop.cycles,
            "settled_after": solution.loop.settled_after,
            "seam_mm": round(1000 * solution.loop.seam, 4),
        },
    )


def transform_drivers(armature, names):
    ad = armature.animation_data
    if ad is None:
        return []
    sim = set(names)
    out = []
    for d in ad.drivers:
        path = d.data_path
        if path.startswith('pose.bones["') and path.split('"]', 1)[1].lstrip(".") in (
            "location",
            "rotation_quaternion",
            "rotation_euler",
            "rotation_axis_angle",
            "scale",
        ):
            bone = path[len('pose.bones["') :].split('"]', 1)[0]
            if bone in sim:
                out.append(f"{bone} {path.split('.')[-1]}[{d.array_index}]")
    return out
