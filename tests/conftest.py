import os
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config" / "closed_centre_ehps"
BENCH = CONFIG / "bench.toml"
SINE = CONFIG / "scenarios" / "sine_25deg.toml"
STEP = CONFIG / "scenarios" / "step_10deg.toml"


def make_setup(scenario=SINE, **overrides):
    from rig.config import RigSetup
    return RigSetup(BENCH, scenario, {tuple(k.split(".")): v for k, v in overrides.items()})


@pytest.fixture(scope="session", autouse=True)
def the_test_process_is_never_made_real_time():
    """No test may leave the test process at a real-time policy or pinned (a daemon made
    in-process applies [realtime] only when asked): the rest of the suite would run on one
    CPU behind it."""
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    yield
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before


@pytest.fixture(scope="session")
def default_replay(tmp_path_factory):
    """One replay of the default scenario, shared by the tests that only read it."""
    from rig.replay import replay
    from tools.logs.mcap_log import read_log
    out = tmp_path_factory.mktemp("replay") / "default.mcap"
    result = replay(make_setup(), out)
    return result, read_log(out)


@pytest.fixture
def config_copy(tmp_path):
    """A writable copy of config/ to break in tests."""
    dst = tmp_path / "config"
    shutil.copytree(CONFIG, dst)
    return dst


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
