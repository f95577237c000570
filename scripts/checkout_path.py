"""Put this checkout on the running Python's import path (a .pth file in its site-packages), so
the scripts import `addon` and `devkit` without touching sys.path: what an editable install
does, for a project that is not a package. Run by `make` when it creates a virtual environment."""

import os
import sysconfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

if __name__ == "__main__":
    path = os.path.join(sysconfig.get_paths()["purelib"], "ridealong-checkout.pth")
    with open(path, "w") as fh:
        fh.write(ROOT + "\n")
    print(f"{path} -> {ROOT}")
