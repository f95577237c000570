"""Runs inside a windowed Blender started with --enable-event-simulate: steps a scenario (a
generator) from a timer, and sends it keys and mouse moves through Blender's own event
simulation, as Blender's tests/python/ui_simulate do. Nothing here knows Ridealong.

A scenario yields what it waits for:
- None: let Blender handle what was sent (a few passes of its event loop);
- a number: that many seconds;
- a callable: until it returns true, polled every 20 ms (`until(pred, timeout)` sets a timeout).
It fills a dict of results; when it ends (or raises) the dict is written as JSON and Blender quits.
"""

import json
import sys
import time
import traceback

import bpy

PASSES = 4  # event-loop passes for simulated events to be handled (Blender's own tests use 3-4)


class until:
    """Wait until `pred()` is true; after `timeout` seconds the scenario fails saying `what`."""

    def __init__(self, pred, timeout=60.0, what=None):
        self.pred, self.timeout, self.what = pred, timeout, what or getattr(pred, "__name__", "a condition")


def window():
    return bpy.context.window_manager.windows[0]


def area(kind):
    """The largest area of a type in the first window (a fresh context would not name it)."""
    areas = [a for a in window().screen.areas if a.type == kind]
    if not areas:
        raise RuntimeError(f"no {kind} area in the window")
    return max(areas, key=lambda a: a.width * a.height)


def region(kind, region_type="WINDOW"):
    return next(r for r in area(kind).regions if r.type == region_type)


def hover(kind="VIEW_3D", region_type="WINDOW", top=False):
    """Move the pointer to the middle of an area's region, so its keymap gets the keys (top: to
    just below its top edge, over the first panel's header, where Ctrl+wheel steps through a
    sidebar's tabs and turns no button)."""
    r = region(kind, region_type)
    x, y = r.x + r.width // 2, (r.y + r.height - 12) if top else (r.y + r.height // 2)
    window().event_simulate(type="MOUSEMOVE", value="NOTHING", x=x, y=y)
    hover.at = (x, y)


hover.at = (100, 100)

_MODIFIERS = {"ctrl": "LEFT_CTRL", "shift": "LEFT_SHIFT", "alt": "LEFT_ALT"}


def key(kind, ctrl=False, shift=False, alt=False, text=None):
    """Press and release a key with modifiers held, as a keyboard sends it: modifiers down,
    the key down and up, modifiers up."""
    win, (x, y) = window(), hover.at
    held = [m for m, on in (("ctrl", ctrl), ("shift", shift), ("alt", alt)) if on]
    flags = {}
    for m in held:
        flags[m] = True
        win.event_simulate(type=_MODIFIERS[m], value="PRESS", x=x, y=y, **flags)
    win.event_simulate(type=kind, value="PRESS", unicode=text, x=x, y=y, **flags)
    if "WHEEL" not in kind:
        win.event_simulate(type=kind, value="RELEASE", x=x, y=y, **flags)
    for m in reversed(held):
        win.event_simulate(type=_MODIFIERS[m], value="RELEASE", x=x, y=y, **flags)
        flags.pop(m)


_NAMED = {" ": "SPACE", "-": "MINUS", ".": "PERIOD", "_": "MINUS"}


def type_text(text):
    """Type text into whatever field has the keyboard (the menu search's, for example)."""
    for ch in text:
        if ch.isalpha():
            key(ch.upper(), shift=ch.isupper(), text=ch)
        elif ch.isdigit():
            key(("ZERO", "ONE", "TWO", "THREE", "FOUR", "FIVE", "SIX", "SEVEN", "EIGHT", "NINE")[int(ch)], text=ch)
        else:
            key(_NAMED[ch], shift=ch == "_", text=ch)


def reports():
    """The messages the user was shown, as the Info editor lists them ('TYPE: text' lines are
    not kept: the text alone, oldest first): one area is turned into an Info editor for a moment,
    its reports copied to the clipboard, and the area turned back."""
    a = (
        area("DOPESHEET_EDITOR")
        if any(x.type == "DOPESHEET_EDITOR" for x in window().screen.areas)
        else area("VIEW_3D")
    )
    kind, ui_type = a.type, a.ui_type
    wm = bpy.context.window_manager
    wm.clipboard = ""
    try:
        a.type = "INFO"
        with bpy.context.temp_override(
            window=window(), area=a, region=next(r for r in a.regions if r.type == "WINDOW")
        ):
            bpy.ops.info.select_all(action="SELECT")
            bpy.ops.info.report_copy()
    finally:
        a.type = kind
        a.ui_type = ui_type
    return [ln for ln in wm.clipboard.splitlines() if ln.strip()]


def run(scenario, result_path, *args):
    """Step `scenario(results, *args)` from a persistent timer (it survives file loads), write
    `results` (with "ok" or "error") to result_path and quit."""
    results = {}
    steps = scenario(results, *args)
    state = {"passes": 0, "wait": None, "started": time.perf_counter()}

    def finish(error=None):
        results["ok"] = error is None
        if error:
            results["error"] = error
        results["seconds"] = round(time.perf_counter() - state["started"], 2)
        with open(result_path, "w") as fh:
            json.dump(results, fh, indent=1, default=str)
        sys.stdout.flush()
        bpy.ops.wm.quit_blender()

    def tick():
        try:
            w = state["wait"]
            if isinstance(w, until):
                if not w.pred():
                    if time.perf_counter() > state["until"]:
                        raise TimeoutError(f"waited {w.timeout} s for {w.what}")
                    return 0.02
            elif state["passes"] < PASSES:
                state["passes"] += 1
                return 0.0
            w = next(steps)
            state["passes"], state["wait"] = 0, None
            if w is None:
                return 0.0
            if callable(w) and not isinstance(w, until):
                w = until(w)
            if isinstance(w, until):
                state["wait"], state["until"] = w, time.perf_counter() + w.timeout
                return 0.0
            state["passes"] = PASSES
            return float(w)
        except StopIteration:
            finish()
        except Exception:  # noqa: BLE001 - written to the results, for the test to show
            finish(traceback.format_exc())
        return None

    bpy.app.timers.register(tick, first_interval=0.5, persistent=True)
