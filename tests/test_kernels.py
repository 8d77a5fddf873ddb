"""The compiled kernels' two ways of running (rig/kernels.py): the library compiled
ahead of time and numba's JIT give the same log, a replay through the library never
imports numba, a stale library is never used, and a library that cannot be built costs a
line on stderr, not the run."""
import os
import subprocess
import sys

import numpy as np
import pytest

from rig import kernels as kernel
from rig.logs.compare import compare
from tests.conftest import ROOT

SCENARIOS = [
    "config/closed_centre_ehps/scenarios/step_10deg.toml",
    "config/wheel_loader_osp/scenarios/step_20rpm.toml",
    "config/steering_unit_end_stop/scenarios/hold_3nm.toml",
    "config/hps_variable_ratio/scenarios/torque_ramp_0p2s.toml",
]


def replay_cli(scenario, out, mode, duration_s=0.5, **env):
    return subprocess.run(
        [sys.executable, "-m", "rig.cli", "replay", scenario, "--out", str(out),
         "--no-progress", "--set", f"scenario.duration_s={duration_s}"],
        cwd=ROOT, env=dict(os.environ, RIG_KERNELS=mode, **env), capture_output=True,
        text=True)


def test_this_process_runs_the_compiled_library():
    """The Makefile builds the library; a suite that fell back to the JIT says so here."""
    assert kernel.kernel_mode() == "compiled"


@pytest.mark.parametrize("scenario", SCENARIOS, ids=lambda s: s.split("/")[1])
def test_compiled_library_and_jit_give_the_same_log(scenario, tmp_path):
    runs = {}
    for mode in kernel.MODES:
        out = tmp_path / f"{mode}.mcap"
        r = replay_cli(scenario, out, mode)
        assert r.returncode == 0, r.stderr
        assert "compiled kernels" not in r.stderr       # neither built nor fell back
        runs[mode] = out
    rows = compare(runs["compiled"], runs["jit"])
    assert rows and all(diff == 0 for _, diff, _ in rows.values()), rows
    assert rows["/plant/truth"][0] >= 250            # 0.5 s at 500 Hz or more


def test_a_replay_through_the_library_never_imports_numba(tmp_path):
    code = ("import sys, runpy; sys.argv = ['rig', 'replay', sys.argv[1], '--out', sys.argv[2],"
            " '--no-progress', '--set', 'scenario.duration_s=0.05'];\n"
            "from rig.cli import main\n"
            "assert main(sys.argv[1:]) == 0\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('numba', 'llvmlite',"
            " 'scipy')))")
    r = subprocess.run([sys.executable, "-c", code, SCENARIOS[0], str(tmp_path / "a.mcap")],
                       cwd=ROOT, env=dict(os.environ, RIG_KERNELS="compiled"),
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_the_library_key_follows_every_kernel_source(tmp_path):
    (tmp_path / "a.py").write_text("@compiled\ndef f(x):\n    return x\n")
    (tmp_path / "b.py").write_text("def g(x):\n    return x\n")      # no kernel
    sources = kernel.kernel_sources(tmp_path)
    assert [p.name for p in sources] == ["a.py"]
    key = kernel.library_key(sources)
    (tmp_path / "b.py").write_text("def g(x):\n    return 2 * x\n")
    assert kernel.library_key(kernel.kernel_sources(tmp_path)) == key
    (tmp_path / "a.py").write_text("@compiled\ndef f(x):\n    return 2 * x\n")
    assert kernel.library_key(kernel.kernel_sources(tmp_path)) != key
    # the installed library is the one of today's sources
    path, name = kernel.library_path()
    assert path.is_file() and name.endswith(kernel.library_key(kernel.kernel_sources()))


def test_the_jit_cache_is_kept_apart_for_every_change_of_a_kernel_source(tmp_path):
    """numba checks a cached kernel against its own file only: a kernel that inlines a
    helper of another module would run the helper's old code from its cache. The JIT's
    cache folder is therefore one per set of kernel sources: a change in the helper's
    module alone gives a new folder (this bit a replay: the plants inline
    rig_plant_models.hydraulics)."""
    (tmp_path / "helper.py").write_text("@compiled\ndef h(x):\n    return x\n")
    (tmp_path / "plant.py").write_text('@compiled("f8(f8)")\ndef k(x):\n    return h(x)\n')
    before = kernel.numba_cache_dir(kernel.kernel_sources(tmp_path))
    assert before.parent == kernel.user_cache() / "numba"
    assert kernel.numba_cache_dir(kernel.kernel_sources(tmp_path)) == before
    (tmp_path / "helper.py").write_text("@compiled\ndef h(x):\n    return 2 * x\n")
    assert kernel.numba_cache_dir(kernel.kernel_sources(tmp_path)) != before
    # a process's own folder is the one of today's sources
    assert kernel.numba_cache_dir() == kernel.numba_cache_dir(kernel.kernel_sources())


def test_a_new_jit_cache_prunes_the_old_ones_as_the_libraries_are(tmp_path):
    """A new per-key JIT cache keeps the KEPT_LIBRARIES - 1 most recently used others
    beside it and removes the flat cache of before the per-key folders; where its own
    folder already exists nothing is touched."""
    import os
    keys = [f"{i:020x}" for i in range(12)]
    for i, key in enumerate(keys):
        (tmp_path / key).mkdir()
        (tmp_path / key / "k.nbi").write_text("")
        os.utime(tmp_path / key, (1e9 + i, 1e9 + i))            # key 11 the newest
    (tmp_path / "closed_centre_ehps_0a42").mkdir()                 # the old flat layout
    kernel._prune_jit_caches(tmp_path, keys[3])                    # exists: no change
    assert len(list(tmp_path.iterdir())) == 13
    kernel._prune_jit_caches(tmp_path, "f" * 20)                   # new
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == keys[12 - (kernel.KEPT_LIBRARIES - 1):]


def test_a_library_that_cannot_be_built_falls_back_to_the_jit(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("")
    out = tmp_path / "run.mcap"
    r = replay_cli(SCENARIOS[0], out, "compiled", duration_s=0.05,
                   RIG_KERNEL_DIR=str(blocker / "kernels"))
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stderr.splitlines() if "compiled kernels" in line]
    assert len(lines) == 1 and "numba's JIT" in lines[0] and str(blocker) in lines[0]
    assert out.is_file()


def test_an_unknown_kernel_mode_is_refused(tmp_path):
    r = replay_cli(SCENARIOS[0], tmp_path / "x.mcap", "fast", duration_s=0.05)
    assert r.returncode == 2
    assert r.stderr.splitlines() == ["rig: RIG_KERNELS: 'fast' is not one of compiled, jit"]
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("prefilter", ["none", "lowpass", "open_centre"])
def test_the_controller_kernel_layout_holds_each_components_arrays(prefilter):
    """The rig controller's kernel reads each component's parameters and state at fixed
    offsets: every component gives exactly the lengths its module declares."""
    from rig_controllers import vehicle_tyre
    from rig_controllers.closed_centre_ehps import load_force, pressure
    from rig_controllers.closed_centre_ehps import prefilter as pf
    from rig_controllers.closed_centre_ehps import rig_controller as steering
    from tests.conftest import CONFIG, make_setup
    ctrl = make_setup(**{"controller.prefilter": prefilter}).make_controller()
    assert len(ctrl.load.parameters()) == load_force.N_LOAD_PARAMETERS
    assert len(ctrl.load.initial_state()) == load_force.N_LOAD_STATE
    assert len(ctrl.prefilter.parameters()) == pf.N_PREFILTER_PARAMETERS
    assert len(ctrl.prefilter.initial_state(0.0)) == pf.N_PREFILTER_STATE
    assert len(ctrl.right.initial_state()) == pressure.N_CHAMBER_STATE
    assert ctrl.right.parameters() == ctrl.left.parameters()      # one set for both
    assert steering.K_VEHICLE == steering.K_CHAMBER + len(ctrl.right.parameters())
    assert len(ctrl._params) == steering.K_VEHICLE + vehicle_tyre.N_VEHICLE_PARAMETERS
    assert len(ctrl._state) == steering.N_STATE
    assert steering.N_STATE == steering.S_VEHICLE + vehicle_tyre.N_VEHICLE_STATE
    truck = make_setup(CONFIG / "scenarios/parking.toml").make_controller()
    assert len(truck.vehicle.parameters()) == vehicle_tyre.N_VEHICLE_PARAMETERS
    assert len(truck.vehicle.initial_state()) == vehicle_tyre.N_VEHICLE_STATE
    assert np.array_equal(truck._params[:steering.K_VEHICLE], ctrl._params[:steering.K_VEHICLE]) \
        == (prefilter == "open_centre")        # the rest the same set-up's


def test_a_build_keeps_the_other_checkouts_libraries(tmp_path):
    """The cache is one user's, shared by their checkouts and venvs: a build keeps the
    newest KEPT_LIBRARIES (the one it made among them) and removes only older ones, so that
    two checkouts of different sources do not rebuild each other's library away."""
    paths = []
    for i in range(12):
        p = tmp_path / f"{kernel.LIBRARY_PREFIX}{i:02d}.so"
        p.write_bytes(b"")
        os.utime(p, (1_000_000 + i, 1_000_000 + i))      # 11 is the newest
        paths.append(p)
    (tmp_path / "other.so").write_bytes(b"")            # not a library of the rig's
    made = paths[0]                                      # the oldest, just made (kept)
    kernel.prune_libraries(tmp_path, keep=made)
    left = sorted(p.name for p in tmp_path.iterdir())
    expected = sorted([made.name, "other.so"]
                      + [p.name for p in paths[-(kernel.KEPT_LIBRARIES - 1):]])
    assert left == expected and len(left) == kernel.KEPT_LIBRARIES + 1
