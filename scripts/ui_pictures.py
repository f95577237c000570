"""The README's pictures of the UI, taken in the real Blender: the panel, a bake in progress, the
live preview on, the authored and the baked pose at the crash's frame side by side.

    scripts/real_blender.sh run python3 scripts/ui_pictures.py [--out docs/images]   (make pictures)

The extension is built from the checkout and installed from its zip into a HOME of its own, then
Blender is driven through its event simulation on blend_samples/car_crash.blend (as tests/ui do).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from tests.ui import install  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "images"))
    args = ap.parse_args(argv)
    if install.BLENDER is None or not os.environ.get("DISPLAY"):
        sys.exit("ui_pictures.py: needs a windowed Blender: run it with scripts/real_blender.sh run (make pictures)")
    with tempfile.TemporaryDirectory() as tmp:
        home, _res, _zip = install.installed_home(tmp)
        shots, result = os.path.join(tmp, "shots"), os.path.join(tmp, "result.json")
        cmd = [install.BLENDER, "--enable-event-simulate", "--window-geometry", "0", "0", "1600", "1000"]
        cmd += [os.path.join(ROOT, "blend_samples", "car_crash.blend")]
        cmd += ["--python-use-system-env", "--python", os.path.join(ROOT, "tests", "ui", "scenarios.py")]
        cmd += ["--", "pictures", result, shots]
        p = subprocess.run(cmd, env=install.scenario_env(home), capture_output=True, text=True, timeout=300)
        res = json.load(open(result)) if os.path.exists(result) else {"ok": False, "error": p.stderr[-3000:]}
        if not res.get("ok"):
            sys.exit(f"ui_pictures.py: Blender failed:\n{res.get('error')}")
        os.makedirs(args.out, exist_ok=True)
        for name in res["pictures"]:
            shutil.copy(os.path.join(shots, name), os.path.join(args.out, name))
            print(os.path.join(args.out, name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
