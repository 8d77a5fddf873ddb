import os
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "closed_centre_ehps"
BENCH = CONFIG / "bench.toml"
SINE = CONFIG / "scenarios" / "sine_25deg.toml"
STEP = CONFIG / "scenarios" / "step_10deg.toml"


def built_once():
    """Environment that points a test's subprocess with a cache of its own (XDG_CACHE_HOME)
    at the compiled kernels and numba's JIT cache of the user's cache, as they were when the
    tests were collected, before any test changed the environment: what such a test is
    about is its own cache's other contents (the DBC's description), not compiling the
    kernels and numba's JIT again (tens of seconds a process)."""
    return dict(_BUILT)


def _built():
    from rig.kernels import kernel_dir, numba_cache_dir
    return {"RIG_KERNEL_DIR": str(kernel_dir()),
            "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR") or str(numba_cache_dir())}


_BUILT: dict = _built()      # at import, in collection: the user's cache, not a test's


def pytest_configure(config):
    """Every `rig test` a test runs writes to the default results store, the user's own
    ($XDG_DATA_HOME): in the tests, a folder of this process's own, never the home's."""
    import tempfile
    os.environ["XDG_DATA_HOME"] = tempfile.mkdtemp(prefix="rig-test-data-")


def make_setup(scenario=SINE, bench=BENCH, **overrides):
    from rig.config import RigSetup
    return RigSetup(bench, scenario, {tuple(k.split(".")): v for k, v in overrides.items()})


@pytest.fixture(autouse=True)
def asammdf_hidden_only_for_the_command_that_hid_it():
    """`rig` hides asammdf from python-can for a command that needs no MF4 (rig.cli.process):
    a command run in the test process must not hide it from the tests after it."""
    hidden_before = sys.modules.get("asammdf", 0) is None
    yield
    if not hidden_before and sys.modules.get("asammdf", 0) is None:
        del sys.modules["asammdf"]


@pytest.fixture(scope="session", autouse=True)
def the_test_process_is_never_made_real_time():
    """No test may leave the test process at a real-time policy or pinned (a daemon made
    in-process applies [realtime] only when asked): the rest of the suite would run on one
    CPU behind it."""
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    yield
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before


@pytest.fixture(autouse=True)
def signal_handlers_restored():
    """A CLI command run in-process (rig.cli.main) installs its stop handlers in the test
    process: each test gets the handlers it started with back."""
    import signal
    sigs = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)
    before = {s: signal.getsignal(s) for s in sigs}
    yield
    for s, h in before.items():
        if signal.getsignal(s) is not h:
            signal.signal(s, h)


@pytest.fixture(scope="session")
def default_replay(tmp_path_factory):
    """One replay of the default scenario, shared by the tests that only read it."""
    from rig.logs.reader import read_log
    from rig.sim.replay import replay
    out = tmp_path_factory.mktemp("replay") / "default.mcap"
    result = replay(make_setup(), out)
    return result, read_log(out)


@pytest.fixture
def config_copy(tmp_path):
    """A writable copy of config/ to break in tests."""
    dst = tmp_path / "config"
    shutil.copytree(CONFIG, dst)
    return dst


def pytest_sessionfinish(session):
    """A pytest-xdist worker hands its adversarial counts to the controller."""
    from tests.adversarial import TRIED
    if hasattr(session.config, "workeroutput"):
        session.config.workeroutput["adversarial"] = dict(TRIED)


def pytest_testnodedown(node, error):
    """The controller adds up each worker's adversarial counts (pytest-xdist)."""
    from tests.adversarial import TRIED
    for k, v in getattr(node, "workeroutput", {}).get("adversarial", {}).items():
        TRIED[k] += v


def pytest_terminal_summary(terminalreporter):
    """The adversarial suite's figure: hostile inputs tried, and how many were refused
    cleanly (exit 2, one line naming the source, no traceback, no file changed) or run."""
    from tests.adversarial import TRIED
    if TRIED["cases"]:
        broke = TRIED["cases"] - TRIED["refused_cleanly"] - TRIED["accepted"]
        terminalreporter.write_line(
            f"adversarial inputs: {TRIED['cases']} tried, {TRIED['refused_cleanly']} refused "
            f"cleanly, {TRIED['accepted']} generated ones harmless and run, {broke} broke the "
            f"promise")


def eq7_as_printed(p, beta0, a, n, p0):
    """The end-stop paper's eq 7 as it prints it, in NumPy (p absolute): the tests' own
    evaluation, beside rig_plant_models.hydraulics.effective_bulk_modulus."""
    import numpy as np
    e = np.exp((p0 - p) / beta0)
    return ((1 - a) * e + a * (p0 / p) ** (1 / n)) \
        / ((1 - a) / beta0 * e + a / (n * p0) * (p0 / p) ** ((n + 1) / n))
