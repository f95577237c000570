"""What keeps a run's files whole: outputs written through a temporary file and renamed into
place (OutputFile), and SIGINT / SIGTERM turned into Interrupted, held while the files are
renamed, so a cancelled run leaves the old files or the new ones, never half of either.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import signal
import socket
import tempfile
import time

from .errors import CliError

HOLD = "RIDEALONG_TEST_HOLD"


class Interrupted(BaseException):
    """SIGINT or SIGTERM: the run stops, cleans up its temporary files and exits 128 + signum.
    A BaseException, so that no `except Exception` on the way swallows it."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum
        self.written = []  # the files already in place when it came (a cancel during the commit)


def _on_signal(signum, _frame):
    raise Interrupted(signum)


def checkpoint(stage):
    """A named point of the run: the bake's stages (sampling, simulating, writing keys), saved
    (the baked file is written under its temporary name) and committed (the baked file and its
    report are in place). With RIDEALONG_TEST_HOLD=STAGE:FILE in the environment the run creates
    FILE when it first reaches STAGE and waits there (two minutes at most) for a signal, so a test
    can cancel it at a known point instead of racing the bake against a clock."""
    want, _, marker = os.environ.get(HOLD, "").partition(":")
    if want != stage or not marker:
        return
    del os.environ[HOLD]  # once per run
    open(marker, "w").close()
    end = time.monotonic() + 120.0
    while time.monotonic() < end:
        time.sleep(0.05)


@contextlib.contextmanager
def signals_held():
    """SIGINT and SIGTERM wait until the block is done (where the platform can hold signals), so
    the baked file and its report are renamed into place both or neither; a signal that arrived
    meanwhile is handled as the block ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def catch_signals():
    """SIGINT and SIGTERM end the run through Interrupted (one line, no traceback, no
    temporary file left). Blender's C code finishes the call it is in first (a save, a frame),
    then the handler runs."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)


class OutputFile:
    """A file of the run's (the baked .blend, the report) written through a temporary file in
    its own folder and renamed into place, so a failed or interrupted run leaves the old file
    (or nothing) there. The temporary file is made when the OutputFile is, which proves the
    folder writable before any work; it is hidden (a leading dot) and named after this host and
    process, so a later run can remove one that a killed run left behind."""

    def __init__(self, path, option):
        self.path, self.option = path, option
        folder, base = os.path.split(path)
        self.prefix = f".{base}.ridealong-{socket.gethostname()}-"
        _remove_stale(folder, self.prefix)
        ext = os.path.splitext(base)[1] or ".tmp"
        try:
            fd, self.tmp = tempfile.mkstemp(prefix=f"{self.prefix}{os.getpid()}-", suffix=ext, dir=folder)
            os.close(fd)
        except OSError as e:
            raise CliError(f"cannot write {option} {path}: its folder is not writable ({e.strerror})") from None

    def commit(self):
        os.replace(self.tmp, self.path)
        self.discard()

    def discard(self):
        """Remove the temporary file (if not committed), and the backup (.blend1) and
        in-progress (@) files Blender makes beside it when it saves over it."""
        if self.tmp is not None:
            for extra in ("", "1", "@"):
                if os.path.exists(self.tmp + extra):
                    os.remove(self.tmp + extra)
            self.tmp = None


def _remove_stale(folder, prefix):
    """Temporary files of this host's runs that were killed before they could clean up."""
    for path in glob.glob(os.path.join(glob.escape(folder), glob.escape(prefix) + "*")):
        m = re.match(r"(\d+)-", os.path.basename(path)[len(prefix) :])
        if not m:
            continue
        try:
            os.kill(int(m.group(1)), 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                os.remove(path)
        except OSError:
            pass  # alive, someone else's: leave it


def check_output_path(path, option, taken):
    """The absolute path of an output, refused (CliError) when it is a folder, its folder does
    not exist, or it is a file the run reads or writes already. taken: {real path: what}."""
    out = os.path.abspath(path)
    if os.path.isdir(out):
        raise CliError(f"{option} {path} is a folder; give a file name")
    folder = os.path.dirname(out)
    if not os.path.isdir(folder):
        raise CliError(f"{option} {path}: the folder {folder} does not exist")
    real = os.path.realpath(out)
    for other, what in taken.items():
        if real == other or (os.path.exists(real) and os.path.exists(other) and os.path.samefile(real, other)):
            raise CliError(f"{option} {path} is {what}; write it to another file")
    taken[real] = f"the {option} file"
    return out
