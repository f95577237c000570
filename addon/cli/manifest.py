"""A batch manifest: the shots a batch or a farm job bakes.

A manifest is a JSON list of shots (or an object with "shots"), or a TOML file of [[shots]]
tables. Paths in it are relative to the manifest's folder. A shot is a table of:

    input          the .blend file to read (required)
    armature       the rider's armature, or a list of them baked in one sweep (required)
    output         where to save the baked file (required)
    name           how the batch's lines and the summary name the shot
    vehicle        the vehicle object (default: the rider's saved vehicle, else its parent)
    vehicle_bone   the bone of a vehicle armature that carries its motion
    colliders      object or collection names (a list, or one comma-separated string), or "none"
    preset         a settings preset
    settings       a table of settings field = value, over the preset
    frames         "START:END"
    report         where its report goes (default: REPORTS/shot-N.json with --reports)
    map            a table of role = bone (or [bones]): a manual mapping
    map_file       a role map as JSON
    allow_partial  true to bake a mapping that lacks roles the settings need
    reduce         the keys' tolerance in degrees (as --reduce): Bezier keys only where needed
    layer          true to bake a layer (as --layer) over the authored action
    onto           "controls" or "deform": where the keys go (as --onto)
    loop           true when the frames are one cycle of a repeating ride (as --loop)
    amount         how much of the secondary motion to bake, 0 to 1 (as --amount)

A key not in this list is refused with its name (a misspelt "preset" would otherwise bake
with the rider's saved settings and exit 0).
"""

from __future__ import annotations

import json
import os
import sys
import tomllib
from dataclasses import dataclass, field, fields

from .errors import NAMES, CliError


@dataclass
class Shot:
    """One shot, its paths made absolute (see the module's docstring for each field)."""

    input: str
    armature: list
    output: str
    name: str | None = None
    vehicle: str | None = None
    vehicle_bone: str | None = None
    colliders: str | None = None  # comma-separated names, or "none"
    preset: str | None = None
    settings: dict = field(default_factory=dict)
    frames: str | None = None
    report: str | None = None
    map: dict = field(default_factory=dict)
    map_file: str | None = None
    allow_partial: bool = False
    reduce: float | None = None
    layer: bool = False
    loop: bool = False
    amount: float | None = None
    onto: str | None = None

    @classmethod
    def of(cls, table, base, report=None):
        """The Shot of a manifest's table, or a CliError naming what it lacks or what is not
        a shot's key. report: where its report goes when it names none."""
        if not isinstance(table, dict):
            raise CliError("a shot must be a table of input, armature, output ...")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise CliError(f"the shot has keys a shot does not have: {', '.join(unknown)} (see the manifest's keys)")
        missing = [k for k in ("input", "armature", "output") if not table.get(k)]
        if missing:
            raise CliError("the shot has no " + ", ".join(missing))
        here = lambda p: p if os.path.isabs(p) else os.path.join(base, p)  # noqa: E731
        arms = table["armature"] if isinstance(table["armature"], list) else [table["armature"]]
        colliders = table.get("colliders")
        if colliders is not None:
            colliders = ",".join(colliders) if isinstance(colliders, list) else str(colliders) or "none"
        return cls(
            input=here(str(table["input"])),
            armature=[str(a) for a in arms],
            output=here(str(table["output"])),
            name=table.get("name"),
            vehicle=str(table["vehicle"]) if table.get("vehicle") else None,
            vehicle_bone=str(table["vehicle_bone"]) if table.get("vehicle_bone") else None,
            colliders=colliders,
            preset=str(table["preset"]) if table.get("preset") else None,
            settings=dict(table.get("settings") or {}),
            frames=str(table["frames"]) if table.get("frames") else None,
            report=here(str(table["report"])) if table.get("report") else report,
            map=dict(table.get("map") or {}),
            map_file=here(str(table["map_file"])) if table.get("map_file") else None,
            allow_partial=bool(table.get("allow_partial")),
            reduce=_number(table.get("reduce"), "reduce", "a number of degrees"),
            layer=bool(table.get("layer")),
            loop=bool(table.get("loop")),
            amount=_number(table.get("amount"), "amount", "a number from 0 to 1"),
            onto=_onto(table.get("onto")),
        )

    def options(self) -> dict:
        """The bake options of this shot, as the parser's names and values."""
        return {
            "input": self.input,
            "output": self.output,
            "armature": list(self.armature),
            "vehicle": self.vehicle,
            "vehicle_bone": self.vehicle_bone,
            "colliders": self.colliders,
            "preset": self.preset,
            "frames": self.frames,
            "report": self.report,
            "sets": [f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in self.settings.items()],
            "maps": [f"{r}={b if isinstance(b, str) else ','.join(b)}" for r, b in self.map.items()],
            "map_file": self.map_file,
            "allow_partial": self.allow_partial,
            "reduce": self.reduce,
            "layer": self.layer,
            "loop": self.loop,
            "amount": self.amount,
            "onto": self.onto,
        }

    def argv(self) -> list:
        """The same options as a command line (a shot of a batch runs in its own process)."""
        o = self.options()
        args = [o["input"], "--output", o["output"]]
        for a in o["armature"]:
            args += ["--armature", a]
        for key, flag in (("vehicle", "--vehicle"), ("vehicle_bone", "--vehicle-bone"), ("preset", "--preset")):
            if o[key]:
                args += [flag, o[key]]
        if o["colliders"] is not None:
            args += ["--colliders", o["colliders"]]
        if o["frames"]:
            args += [f"--frames={o['frames']}"]
        if o["report"]:
            args += ["--report", o["report"]]
        for item in o["sets"]:
            args += ["--set", item]
        for item in o["maps"]:
            args += ["--map", item]
        if o["map_file"]:
            args += ["--map-file", o["map_file"]]
        if o["allow_partial"]:
            args += ["--allow-partial"]
        if o["reduce"] is not None:
            args += ["--reduce", repr(o["reduce"])]
        if o["layer"]:
            args += ["--layer"]
        if o["loop"]:
            args += ["--loop"]
        if o["amount"] is not None:
            args += ["--amount", repr(o["amount"])]
        if o["onto"]:
            args += ["--onto", o["onto"]]
        return args


def _onto(value):
    """A shot's `onto`: None, "controls" or "deform" (a CliError otherwise)."""
    if value is None or value in ("controls", "deform"):
        return value
    raise CliError(f'the shot\'s onto must be "controls" or "deform", not {value!r}')


def _number(value, key, what):
    """A shot's number: None when absent, else a float (a CliError naming the key otherwise)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CliError(f"the shot's {key} must be {what}, not {value!r}")
    return float(value)


@dataclass
class Manifest:
    """The shots' tables as the file holds them (a bad shot fails alone, when it runs)."""

    path: str
    tables: list

    @property
    def base(self) -> str:
        return os.path.dirname(os.path.abspath(self.path))

    @classmethod
    def load(cls, path):
        if not os.path.isfile(path):
            raise CliError(f"batch manifest not found: {path}")
        try:
            if path.lower().endswith(".toml"):
                with open(path, "rb") as fh:
                    data = tomllib.load(fh)
            else:
                with open(path) as fh:
                    data = json.load(fh)
        except (ValueError, OSError) as e:
            raise CliError(f"cannot read batch manifest {path}: {e}") from None
        shots = data.get("shots") if isinstance(data, dict) else data
        if not isinstance(shots, list) or not shots:
            raise CliError(f"batch manifest {path} lists no shots (expected a list, or 'shots')")
        return cls(path, shots)

    def __len__(self):
        return len(self.tables)

    def report_of(self, index, reports):
        """Where shot `index` (0-based) writes its report: its own `report`, else
        reports/shot-N.json with --reports, else nowhere (None)."""
        table = self.tables[index]
        if isinstance(table, dict) and table.get("report"):
            r = str(table["report"])
            return r if os.path.isabs(r) else os.path.join(self.base, r)
        return os.path.join(reports, f"shot-{index + 1}.json") if reports else None

    def shot(self, index, reports=None) -> Shot:
        return Shot.of(self.tables[index], self.base, self.report_of(index, reports))

    def label(self, index) -> str:
        t = self.tables[index]
        if not isinstance(t, dict):
            return f"shot {index + 1}"
        return t.get("name") or os.path.basename(str(t.get("input", f"shot {index + 1}")))

    def check_outputs(self):
        """Refuse a manifest whose shots would write over an input or each other's files,
        before any shot runs (each shot's own run checks the rest of its paths)."""
        here = lambda p: os.path.realpath(p if os.path.isabs(p) else os.path.join(self.base, p))  # noqa: E731
        taken = {}
        for i, shot in enumerate(self.tables):
            if isinstance(shot, dict) and shot.get("input"):
                taken.setdefault(here(str(shot["input"])), f"the input of shot {i + 1}")
        for i, shot in enumerate(self.tables):
            if not isinstance(shot, dict):
                continue
            for key in ("output", "report"):
                if shot.get(key):
                    real = here(str(shot[key]))
                    if real in taken:
                        raise CliError(
                            f"shot {i + 1}'s {key} {shot[key]} is {taken[real]}; give every shot "
                            "its own output and report files"
                        )
                    taken[real] = f"the {key} of shot {i + 1}"


def launcher():
    """The start of a command line that bakes in a new process: the checkout's script with this
    Python, or under a Blender binary Blender with the script (or, from the installed
    extension, Blender with its command)."""
    script = NAMES.script
    if script is not None and "--" not in sys.argv:
        return [sys.executable, script, "bake"]
    import bpy

    if not bpy.app.binary_path:
        raise CliError(
            "a batch runs each shot in a Blender of its own, and the bpy module has no Blender binary: run the "
            "batch with scripts/bake.py from a checkout, or with `blender -b --command ridealong batch ...`"
        )
    if script is not None:
        return [bpy.app.binary_path, "-b", "--factory-startup", "--python", script, "--", "bake"]
    return [bpy.app.binary_path, "-b", "--command", "ridealong", "bake"]
