"""Traceability: which software, which configuration files, which unit, who and where.

Every log (replay, bench run, tare, test step) carries `rig.provenance`: the software's
commit and whether its tree had uncommitted changes, the SHA-256 of every configuration
file the run was read from (as parsed: rig.config records the bytes it read), and the unit
under test, operator and station where they are given. A test record (rig.bench.record)
carries the same object.
"""
import functools
import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent      # the project's checkout (or site-packages)
GIT_TIMEOUT_S = 5.0


def installed_version(dist="ehps-rig"):
    """The installed version of a distribution (the rig's, by default), or None where it
    is not installed (a checkout run without `pip install`)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def software():
    """{"commit", "dirty"} of the rig's own checkout: the commit's hash and whether tracked
    files differ from it; "unknown" and None where the rig does not run from a git checkout
    (an installed wheel) or git is missing."""
    if not (ROOT / ".git").exists():
        return {"commit": "unknown", "dirty": None}
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0", "LC_ALL": "C"}
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], env=env,
                              capture_output=True, text=True, timeout=GIT_TIMEOUT_S)
        status = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                 "--untracked-files=no"], env=env, capture_output=True,
                                text=True, timeout=GIT_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired):
        return {"commit": "unknown", "dirty": None}
    if head.returncode != 0 or status.returncode != 0:
        return {"commit": "unknown", "dirty": None}
    return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


def config_files(setup):
    """{path: SHA-256} of the files `setup` was read from, paths relative to the working
    directory where they lie below it."""
    cwd = Path.cwd()
    out = {}
    for path, digest in sorted(setup.file_sha256.items()):
        p = Path(path)
        try:
            p = p.relative_to(cwd)
        except ValueError:
            pass
        out[str(p)] = digest
    return out


def provenance(setup, dut=None, operator=None, station=None):
    """The run's traceability record (strict-JSON-able)."""
    return {**software(), "config_sha256": config_files(setup),
            "dut": dut, "operator": operator, "station": station}
