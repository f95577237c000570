"""Every tunable of the solver: one frozen dataclass, its units, defaults, ranges and presets.

Settings flow one way: the Blender PropertyGroup (or the command line) builds a `Settings`,
the solver only reads it. Each field carries metadata used for validation and for listings:
``unit``, ``min``/``max`` (inclusive) or ``choices``, and ``doc`` (the tooltip).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from .errors import SettingsError


def _f(default, unit, lo=None, hi=None, doc="", choices=None, group="general"):
    return field(
        default=default, metadata={"unit": unit, "min": lo, "max": hi, "doc": doc, "choices": choices, "group": group}
    )


@dataclass(frozen=True)
class Settings:
    """All solver settings. Stiffness values are alpha of the talk's eq. 1, per solver tick."""

    # How much of the secondary motion is baked, 1 all of it.
    amount: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the secondary motion is baked: the particles' deviation from their goals, the balance's lean "
        "and the head's levelling are scaled by it before the bone lengths and the hand, foot and pelvis contacts "
        "are restored, so the contacts hold at any amount; 0 gives the authored pose",
        group="output",
    )
    # How much of each body part's own motion is baked, on top of `amount`.
    amount_spine: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the spine's and clavicles' own motion is baked (times amount): at 0 they keep their "
        "authored turn on the pelvis and ride along with it while the rest is simulated",
        group="output",
    )
    amount_neck_head: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the neck's and head's own motion (and the head's levelling) is baked (times amount): at 0 "
        "they keep their authored turn on the chest and ride along with it",
        group="output",
    )
    amount_arms: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the arms' own motion is baked (times amount): at 0 they keep their authored turn on the "
        "chest and ride along with it; held hands still hold",
        group="output",
    )
    amount_legs: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the legs' own motion is baked (times amount): at 0 they keep their authored turn on the "
        "pelvis and ride along with it (simulate the upper body only); held feet still hold",
        group="output",
    )
    # Per-region stiffness: 1 follows the authored pose exactly, 0 has no restoring force.
    stiffness_pelvis: float = _f(0.3, "1/tick", 0.0, 1.0, "Stiffness of the pelvis particle", group="stiffness")
    stiffness_spine: float = _f(0.05, "1/tick", 0.0, 1.0, "Stiffness of the spine and clavicles", group="stiffness")
    stiffness_neck_head: float = _f(0.04, "1/tick", 0.0, 1.0, "Stiffness of the neck and head", group="stiffness")
    stiffness_arms: float = _f(0.08, "1/tick", 0.0, 1.0, "Stiffness of the arms and hands", group="stiffness")
    stiffness_legs: float = _f(0.2, "1/tick", 0.0, 1.0, "Stiffness of the legs and feet", group="stiffness")
    lateral_sway: float = _f(
        3.0,
        "x",
        1.0,
        10.0,
        "How many times as far the trunk sways across the rider (its left-right axis, fixed in the vehicle) as "
        "fore and aft under the same acceleration: a seat back gives no support sideways, so the pelvis rolls "
        "and slides on the cushion and the trunk sways out of a turn. 1 sways as fore and aft",
        group="stiffness",
    )
    sized_tone: bool = _f(
        True,
        "bool",
        doc="Muscle tone sized to the body, as if it held its own weight: a rider s times an adult's size (1.75 m) "
        "moves like a scaled copy of the adult, s times as far, its stiffness and the lengths of its tether and "
        "belt sized with it; off, every size gets the adult's tone and lengths (a child moves as many centimetres "
        "as an adult, so turns farther)",
        group="stiffness",
    )
    recovery_damping: float = _f(
        0.6,
        "ratio",
        0.0,
        2.0,
        "Damping ratio of a body part's return to its pose: 1 comes back without a whip or an overshoot, as "
        "muscles do; 0 keeps the talk's equation, whose only damping is the (1 - stiffness) kept of the "
        "velocity (a ratio near 0.1 at the default stiffness)",
        group="stiffness",
    )

    # Oscillation removal (talk section 1.3).
    calm_enabled: bool = _f(
        True, "bool", doc="Stiffen the body while the vehicle's acceleration is small", group="calm"
    )
    calm_stiffness: float = _f(0.6, "1/tick", 0.0, 1.0, "Stiffness reached when the vehicle is calm", group="calm")
    calm_sigma: float = _f(
        1.0,
        "m/s^2",
        1e-3,
        100.0,
        "Width of the Gaussian: accelerations well above it leave stiffness as set",
        group="calm",
    )
    calm_rise_time: float = _f(
        0.5,
        "s",
        0.0,
        10.0,
        "Time the stiffening takes to rise fully once the vehicle is calm (a person re-bracing after a jolt); "
        "it falls at once when the vehicle moves. 0 follows the acceleration at once",
        group="calm",
    )
    accel_smoothing: float = _f(
        0.05, "s", 0.0, 2.0, "Time width (sigma) of the smoothing of the vehicle's acceleration", group="calm"
    )

    # Solver clock and forces.
    solver_rate: float = _f(
        60.0, "Hz", 10.0, 1000.0, "Fixed solver rate, independent of the scene frame rate", group="solver"
    )
    gravity_scale: float = _f(
        1.0,
        "x",
        0.0,
        10.0,
        "World gravity multiplier; the authored pose is what the rider holds at 1 g, so only the difference "
        "from 1 sags or lifts the body",
        group="solver",
    )
    user_force_x: float = _f(0.0, "N", -1e5, 1e5, "Extra whole-body force along world X", group="solver")
    user_force_y: float = _f(0.0, "N", -1e5, 1e5, "Extra whole-body force along world Y", group="solver")
    user_force_z: float = _f(0.0, "N", -1e5, 1e5, "Extra whole-body force along world Z", group="solver")
    body_mass: float = _f(
        75.0, "kg", 1.0, 500.0, "Total body mass, split over the body by de Leva's fractions", group="solver"
    )
    preroll_frames: int = _f(0, "frames", 0, 100000, "Frames simulated before the first baked frame", group="solver")
    cut_distance: float = _f(
        5.0, "m", 1e-3, 1e6, "A vehicle jump longer than this in one frame is a cut: the body resets", group="solver"
    )
    cut_angle: float = _f(
        45.0,
        "deg",
        0.1,
        180.0,
        "A vehicle turn larger than this in one frame is a cut: the body resets",
        group="solver",
    )
    cut_acceleration: float = _f(
        1000.0,
        "m/s^2",
        10.0,
        1e7,
        "A vehicle whose speed changes in one frame by more than this acceleration would allow (about 100 g "
        "by default) has jumped: a cut, however short the jump",
        group="solver",
    )

    # Contacts and strain limiting (talk section 1.2).
    contact_hands: bool = _f(
        True, "bool", doc="Hold the hands where the authored pose has them on the vehicle", group="contacts"
    )
    contact_feet: bool = _f(
        True, "bool", doc="Hold the feet where the authored pose has them on the vehicle", group="contacts"
    )
    contact_pelvis: bool = _f(
        True, "bool", doc="Keep the pelvis on the seat, within the tether radius", group="contacts"
    )
    pin_hands: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How strongly the hands are drawn to their contact (1 = held exactly)",
        group="contacts",
    )
    pin_feet: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How strongly the feet are drawn to their contact (1 = held exactly)",
        group="contacts",
    )
    hold_hand_l: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "The left hand's hold on its contact (with contact_hands on): 1 holds it, 0 lets go and the arm swings "
        "free; keyed back up, the hand returns to its grip as the value rises, in hold_blend_time at the "
        "quickest, and is held again at 1",
        group="contacts",
    )
    hold_hand_r: float = _f(
        1.0, "fraction", 0.0, 1.0, "The right hand's hold on its contact: as hold_hand_l", group="contacts"
    )
    hold_foot_l: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "The left foot's hold on its contact (with contact_feet on): as hold_hand_l, for the foot",
        group="contacts",
    )
    hold_foot_r: float = _f(
        1.0, "fraction", 0.0, 1.0, "The right foot's hold on its contact: as hold_hand_l", group="contacts"
    )
    hold_blend_time: float = _f(
        0.25,
        "s",
        0.01,
        5.0,
        "The quickest a hand or foot let go returns to its grip when its hold is keyed back to 1 (eased in and "
        "out, without a jump)",
        group="contacts",
    )
    pin_pelvis: float = _f(
        0.0,
        "fraction",
        0.0,
        1.0,
        "How strongly the pelvis is drawn to the seat inside its tether (1 = nailed)",
        group="contacts",
    )
    tether_radius: float = _f(
        0.05, "m", 0.0, 1.0, "How far the pelvis may leave its authored position on the seat", group="contacts"
    )
    shoulder_belt: float = _f(
        0.0,
        "m",
        0.0,
        1.0,
        "A shoulder belt: how far the top of the spine (the chest, where the belt crosses it) may leave its "
        "authored place on the seat; 0 is no belt. The lap belt is the pelvis tether",
        group="contacts",
    )
    fabrik_iterations: int = _f(10, "count", 1, 200, "Cap on FABRIK iterations per solver tick", group="contacts")
    fabrik_tolerance: float = _f(
        1e-4, "m", 1e-9, 0.1, "FABRIK stops when every contact is this close", group="contacts"
    )

    # Colliders (the shapes come with the shot: FrameInputs.colliders).
    collision_pelvis: float = _f(
        1.0,
        "x",
        0.0,
        3.0,
        "Collision radius of the pelvis, as a share of an adult's in proportion to the body's size (8 cm at "
        "1.75 m); 0: the pelvis passes through colliders",
        group="colliders",
    )
    collision_spine: float = _f(
        1.0, "x", 0.0, 3.0, "Collision radius of the spine and clavicles (chest 10 cm at 1.75 m)", group="colliders"
    )
    collision_neck_head: float = _f(
        1.0, "x", 0.0, 3.0, "Collision radius of the neck and head (head 10 cm at 1.75 m)", group="colliders"
    )
    collision_arms: float = _f(
        1.0, "x", 0.0, 3.0, "Collision radius of the arms and hands (upper arm 4.5 cm at 1.75 m)", group="colliders"
    )
    collision_legs: float = _f(
        1.0, "x", 0.0, 3.0, "Collision radius of the legs and feet (thigh 7 cm at 1.75 m)", group="colliders"
    )
    collision_friction: float = _f(
        0.3,
        "fraction",
        0.0,
        1.0,
        "Share of a body part's slide along a collider (relative to it) held back every 1/60 s while it touches it",
        group="colliders",
    )

    # Joint limits, relative to the authored pose.
    joint_limits: bool = _f(
        True, "bool", doc="Limit joints: hinges at elbows and knees, cones elsewhere", group="limits"
    )
    cone_spine: float = _f(30.0, "deg", 0.0, 180.0, "Cone limit of spine joints and clavicles", group="limits")
    cone_neck: float = _f(45.0, "deg", 0.0, 180.0, "Cone limit of the neck and head", group="limits")
    cone_limb: float = _f(100.0, "deg", 0.0, 180.0, "Cone limit of shoulders and hips", group="limits")
    cone_extremity: float = _f(60.0, "deg", 0.0, 180.0, "Cone limit of wrists, ankles and toes", group="limits")
    hinge_max: float = _f(160.0, "deg", 1.0, 180.0, "Largest bend of elbows and knees", group="limits")
    hinge_twist: float = _f(
        45.0,
        "deg",
        0.0,
        90.0,
        "How far the bend plane of an elbow or knee may turn from the authored one",
        group="limits",
    )

    # Balance IK (talk section 2): goal poses that keep the centre of mass over the support.
    balance_enabled: bool = _f(
        True, "bool", doc="Adapt the authored pose so the centre of mass stays over the support", group="balance"
    )
    balance_mode: str = _f(
        "SEATED",
        "enum",
        doc="SEATED: pelvis on the seat, hands and feet hold. STANDING: feet hold, the body may shift",
        choices=("SEATED", "STANDING"),
        group="balance",
    )
    balance_reference: str = _f(
        "AUTHORED",
        "enum",
        doc="Where the centre of mass should be: AUTHORED (where the authored pose has it over the support, "
        "upright), CENTROID (centre of the support polygon), CLOSEST (nearest point of the support polygon, "
        "only when outside it)",
        choices=("AUTHORED", "CENTROID", "CLOSEST"),
        group="balance",
    )
    com_weight: float = _f(
        1.0,
        "fraction",
        0.0,
        1.0,
        "How much of the centre of mass's offset from the reference point the balance corrects",
        group="balance",
    )
    balance_damping: float = _f(
        0.02, "m", 1e-4, 1.0, "Damping of the least-squares solve (larger is steadier, less exact)", group="balance"
    )
    balance_iterations: int = _f(8, "count", 1, 100, "Iterations of the balance solve per frame", group="balance")
    lean_into_acceleration: float = _f(
        0.0,
        "x",
        0.0,
        1.0,
        "Balance against this share of what the body feels (gravity minus the vehicle's acceleration, after the "
        "reaction time), so riders lean into turns; the rest of the posture is held upright in the vehicle when "
        "seated, in the world when standing",
        group="balance",
    )
    balance_max_lean: float = _f(
        10.0,
        "deg",
        0.0,
        60.0,
        "The most the rider leans against what it feels, away from its upright: a person who would have to lean "
        "farther steps or holds on",
        group="balance",
    )
    balance_limit: float = _f(
        1.5,
        "m/s^2",
        0.0,
        50.0,
        "Standing: the largest acceleration the rider can balance against with its feet in place (people keep "
        "their balance under 1 m/s^2 of braking and must step or grab at 2.5); the part of what it feels beyond "
        "this is not balanced and pitches the body with the pull instead. Set it high for a rider who would step",
        group="balance",
    )
    unbalanced_response: float = _f(
        0.5,
        "x",
        0.0,
        2.0,
        "Standing: how far the force beyond balance_limit carries the body with the pull, as a share of how far "
        "the centre of mass would lean against it to balance it; the body folds at the ankles, knees and hips and "
        "comes back when the pull ends. 0 leaves the body to its stiffness alone",
        group="balance",
    )
    unbalanced_recovery_time: float = _f(
        0.7,
        "s",
        0.0,
        5.0,
        "Standing: how long the body takes to come back once the unbalanced pull ends (a first-order lag; the "
        "pull itself acts at once)",
        group="balance",
    )
    step: bool = _f(
        False,
        "bool",
        doc="Standing, nothing held: step when the pull beyond balance_limit is more than step_threshold (a foot "
        "lifts, swings forward and plants where the capture point says), and step back when it ends; off, the "
        "feet stay where the authored pose puts them",
        group="balance",
    )
    step_threshold: float = _f(
        0.5,
        "m/s^2",
        0.0,
        50.0,
        "Standing: how far the pull along the rider's facing must go beyond balance_limit before it steps",
        group="balance",
    )
    step_reaction_time: float = _f(
        0.2,
        "s",
        0.0,
        2.0,
        "Standing: how long the pull must last beyond the threshold before a step starts",
        group="balance",
    )
    step_time: float = _f(0.45, "s", 0.05, 2.0, "Standing: how long a step's swing takes", group="balance")
    step_height: float = _f(
        0.05, "m", 0.0, 0.5, "Standing: how high a stepping foot lifts (at an adult's size)", group="balance"
    )
    step_length_min: float = _f(
        0.15, "m", 0.0, 2.0, "Standing: the shortest step (at an adult's size)", group="balance"
    )
    step_length_max: float = _f(
        0.4, "m", 0.0, 2.0, "Standing: the longest step, a stride (at an adult's size)", group="balance"
    )
    step_return_time: float = _f(
        0.5,
        "s",
        0.0,
        5.0,
        "Standing: how long after the pull has dropped under the threshold the feet step back to the authored "
        "stance (one at a time)",
        group="balance",
    )
    balance_reaction_time: float = _f(
        0.25,
        "s",
        0.0,
        2.0,
        "How late the balance answers what the body feels (a person's reaction time); 0 answers at once",
        group="balance",
    )
    head_level: float = _f(
        0.0,
        "fraction",
        0.0,
        1.0,
        "Keep the head's roll level with the horizon by this share, as drivers keep their eyes level and tilt "
        "their heads into a turn while the body sways out; 0 leaves the head as the body carries it",
        group="balance",
    )
    head_level_reaction_time: float = _f(
        0.2, "s", 0.0, 2.0, "How late the head levels itself (a first-order lag)", group="balance"
    )
    posture_weight: float = _f(
        0.5, "x", 0.0, 1.0, "Pull back toward the authored pose in the balance solve's spare freedom", group="balance"
    )
    balance_max_shift: float = _f(
        0.6,
        "m",
        0.0,
        10.0,
        "A frame that would need the centre of mass moved farther keeps its authored pose",
        group="balance",
    )

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _check(f, getattr(self, f.name))

    def sized(self, size: float) -> Settings:
        """These settings for a body `size` times the reference adult's (Body.size over its
        size), when sized_tone is on: a spring of stiffness alpha per tick has omega^2 =
        alpha / h^2, and a body scaled by s holding its own weight (its tone ~ m g d ~ s^4, its
        inertia ~ m d^2 ~ s^5) has omega^2 / s, so each stiffness becomes 1 - (1 - alpha)^(1/s)
        (alpha / s where alpha is small; 0 and 1 stay), and the tether's and the belt's slack and
        the balance's largest shift are s times as long."""
        if not self.sized_tone or size <= 0 or abs(size - 1.0) < 1e-12:
            return self
        changes = {name: 1.0 - (1.0 - getattr(self, name)) ** (1.0 / size) for name in _STIFFNESSES}
        for name in ("tether_radius", "shoulder_belt", "balance_max_shift"):
            hi = _FIELDS[name].metadata["max"]
            changes[name] = min(getattr(self, name) * size, hi) if hi is not None else getattr(self, name) * size
        return dataclasses.replace(self, **changes)

    def replace(self, **changes) -> Settings:
        """A copy with some fields changed, validated; unknown names raise SettingsError."""
        unknown = sorted(set(changes) - set(field_names()))
        if unknown:
            raise SettingsError(f"unknown settings field {unknown[0]!r}; see the list of settings")
        return dataclasses.replace(self, **changes)

    @property
    def user_force(self) -> tuple[float, float, float]:
        """Whole-body user force in newtons, world axes."""
        return (self.user_force_x, self.user_force_y, self.user_force_z)

    @property
    def tick(self) -> float:
        """Solver step h in seconds."""
        return 1.0 / self.solver_rate


def _check(f: dataclasses.Field, value) -> None:
    meta = f.metadata
    if f.type in ("str", str) and not meta.get("choices"):
        return
    if f.type in ("bool", bool):
        if not isinstance(value, bool):
            raise SettingsError(f"settings field {f.name!r} must be true or false, got {value!r}")
        return
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise SettingsError(f"settings field {f.name!r} must be one of {', '.join(meta['choices'])}, got {value!r}")
        return
    want_int = f.type in ("int", int)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (want_int and not isinstance(value, int)):
        kind = "an integer" if want_int else "a number"
        raise SettingsError(f"settings field {f.name!r} must be {kind}, got {value!r}")
    if not math.isfinite(value):
        raise SettingsError(f"settings field {f.name!r} must be finite, got {value!r}")
    lo, hi = meta.get("min"), meta.get("max")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise SettingsError(
            f"settings field {f.name!r} = {value!r} is out of range [{lo}, {hi}] {meta['unit']}".rstrip()
        )


def field_names() -> list[str]:
    return [f.name for f in dataclasses.fields(Settings)]


_FIELDS = {f.name: f for f in dataclasses.fields(Settings)}
# The stiffnesses per tick that sized() sizes with the body.
_STIFFNESSES = tuple(n for n in _FIELDS if n.startswith("stiffness_")) + ("calm_stiffness",)


# The settings that may be keyed over a shot (a keyframe in Blender, FrameInputs.curves in the
# solver): what the per-tick step reads. The rest shape the solve itself and are one number.
KEYABLE = (
    "amount",
    "stiffness_pelvis",
    "stiffness_spine",
    "stiffness_neck_head",
    "stiffness_arms",
    "stiffness_legs",
    "calm_stiffness",
    "head_level",
    "gravity_scale",
    "lateral_sway",
    "amount_spine",
    "amount_neck_head",
    "amount_arms",
    "amount_legs",
    "hold_hand_l",
    "hold_hand_r",
    "hold_foot_l",
    "hold_foot_r",
    "pin_hands",
    "pin_feet",
    "pin_pelvis",
    "lean_into_acceleration",
    "balance_reaction_time",
    "balance_max_lean",
    "balance_limit",
)
# The amount of each body part (the settings region it scales).
PART_AMOUNTS = {"spine": "amount_spine", "neck_head": "amount_neck_head", "arms": "amount_arms", "legs": "amount_legs"}
# The hold of each contact group (Body.contacts' keys).
HOLDS = {"hand.L": "hold_hand_l", "hand.R": "hold_hand_r", "foot.L": "hold_foot_l", "foot.R": "hold_foot_r"}


def field_metadata(name: str) -> dict:
    """A settings field's unit, range, doc and group."""
    return dict(_FIELDS[name].metadata)


def describe_fields() -> list[dict]:
    """One dict per field: name, type, unit, default, min, max, choices, group, doc, keyable."""
    out = []
    for f in dataclasses.fields(Settings):
        m = f.metadata
        out.append(
            {
                "name": f.name,
                "type": f.type if isinstance(f.type, str) else f.type.__name__,
                "unit": m["unit"],
                "default": f.default,
                "min": m["min"],
                "max": m["max"],
                "choices": m["choices"],
                "group": m["group"],
                "doc": m["doc"],
                "keyable": f.name in KEYABLE,
            }
        )
    return out


def parse_value(name: str, text: str):
    """Parse a command-line string for field `name` into the field's type."""
    fields = {f.name: f for f in dataclasses.fields(Settings)}
    if name not in fields:
        raise SettingsError(f"unknown settings field {name!r}; see the list of settings")
    kind = fields[name].type
    kind = kind if isinstance(kind, str) else kind.__name__
    t = text.strip()
    if kind == "bool":
        low = t.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise SettingsError(f"settings field {name!r} must be true or false, got {text!r}")
    try:
        if kind == "int":
            return int(t)
        if kind == "float":
            return float(t)
    except ValueError:
        raise SettingsError(
            f"settings field {name!r} must be {'an integer' if kind == 'int' else 'a number'}, got {text!r}"
        ) from None
    return t


# Presets: overrides on top of the defaults. `rigid` reproduces the authored animation exactly.
PRESETS: dict[str, dict] = {
    "default": {},
    "car_driver": {},
    "car_passenger": {"contact_hands": False, "stiffness_arms": 0.1},
    # Lap belt: the pelvis tether at 3 cm; shoulder belt: the chest within 5 cm; a belted body
    # braced against the belt comes back more damped.
    "car_driver_belted": {"shoulder_belt": 0.05, "tether_radius": 0.03, "recovery_damping": 0.8},
    "car_passenger_belted": {
        "contact_hands": False,
        "stiffness_arms": 0.1,
        "shoulder_belt": 0.05,
        "tether_radius": 0.03,
        "recovery_damping": 0.8,
    },
    "motorbike_rider": {
        "stiffness_spine": 0.08,
        "stiffness_neck_head": 0.06,
        "lean_into_acceleration": 1.0,
        "balance_max_lean": 30.0,
        "tether_radius": 0.03,
    },
    "tractor_driver": {"stiffness_pelvis": 0.15, "stiffness_spine": 0.06, "tether_radius": 0.08},
    "speedboat_passenger": {
        "contact_hands": False,
        "stiffness_spine": 0.05,
        "stiffness_arms": 0.1,
        "tether_radius": 0.06,
    },
    # Standing, a rider balances against all it feels (it leans into turns and against braking).
    "truck_bed_standing": {
        "balance_mode": "STANDING",
        "step": True,
        "lean_into_acceleration": 1.0,
        "contact_hands": False,
        "contact_pelvis": False,
        "stiffness_pelvis": 0.1,
        "stiffness_legs": 0.3,
    },
    # Standing and holding a rail, a strap or a pole: the hands are contacts on the vehicle, and
    # the arms carry most of the pull the feet cannot hold.
    "standing_holding_on": {
        "balance_mode": "STANDING",
        "step": True,
        "lean_into_acceleration": 1.0,
        "contact_hands": True,
        "contact_pelvis": False,
        "stiffness_pelvis": 0.1,
        "stiffness_legs": 0.3,
        "unbalanced_response": 0.25,
    },
    "rigid": {
        "stiffness_pelvis": 1.0,
        "stiffness_spine": 1.0,
        "stiffness_neck_head": 1.0,
        "stiffness_arms": 1.0,
        "stiffness_legs": 1.0,
        "balance_enabled": False,
    },
}
PRESET_DOCS = {
    "default": "The defaults: a seated driver",
    "car_driver": "Seated, hands on the wheel, feet on the pedals",
    "car_passenger": "Seated, hands free, feet on the floor",
    "car_driver_belted": "The car driver with lap and shoulder belt",
    "car_passenger_belted": "The car passenger with lap and shoulder belt",
    "motorbike_rider": "Hands on the bars, feet on the pegs, leaning into turns",
    "tractor_driver": "Seated on rough ground: the hips move on the seat",
    "speedboat_passenger": "Seated, hands free, over waves",
    "truck_bed_standing": "Standing on a truck bed or deck: feet hold, the body balances, and a pull it cannot "
    "balance throws it and makes it step",
    "standing_holding_on": "Standing, the hands holding a rail, a strap or a pole: the arms hold the body",
    "rigid": "Stiffness 1, balance off: the authored animation exactly",
}


def preset(name: str, **overrides) -> Settings:
    """The named preset as Settings, with optional field overrides."""
    if name not in PRESETS:
        raise SettingsError(f"unknown preset {name!r}; presets are: {', '.join(sorted(PRESETS))}")
    return Settings().replace(**{**PRESETS[name], **overrides})
