"""A new test article's skeleton (`rig articles --new NAME`) and the article protocol
(rig.config.article): the skeleton loads and replays in a project folder of its own, its plant follows
the first-order law evaluated independently (scipy's zero-order-hold discretisation of
p_max / (tau s + 1)), its PI loop settles on the reference; an entry point that lacks a
part of the protocol is refused with one line naming it."""
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import cont2discrete

from rig.logs.reader import read_log
from tests.conftest import ROOT

NAME = "test_valve"


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A lab's own project folder, empty until the CLI writes the skeleton into it: the
    article loads from there beside the installed ones, with nothing installed."""
    root = tmp_path_factory.mktemp("project")
    out = _rig(root, "articles", "--new", NAME)
    assert out.returncode == 0, out.stderr
    return root


def _rig(root, *args):
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=root,
                          capture_output=True, text=True, timeout=300)


def test_skeleton_is_listed_and_replays_as_its_law_says(project):
    listed = json.loads(_rig(project, "articles", "--json").stdout)
    assert NAME in [r["article"] for r in listed]
    log_path = project / "step.mcap"
    out = _rig(project, "replay", f"config/{NAME}/scenarios/step.toml", "--out", str(log_path))
    assert out.returncode == 0, out.stderr
    log = read_log(log_path)
    truth = log.channels["/plant/truth"]
    p = np.array([m["pressure_pa"] for m in truth.payloads])
    u = np.array([m["valve_frac"] for m in truth.payloads])
    # the plant, independently: p_max / (tau s + 1) held over each 1 ms period
    p_max, tau, dt = 200.0e5, 0.1, 1.0e-3
    ad, bd, _, _, _ = cont2discrete((np.array([[-1.0 / tau]]), np.array([[p_max / tau]]),
                                     np.eye(1), np.zeros((1, 1))), dt,
                                    method="zoh")
    expected = np.empty_like(p)
    prev = 0.0
    for k in range(len(p)):
        prev = ad[0, 0] * prev + bd[0, 0] * u[k]
        expected[k] = prev
    assert np.max(np.abs(p - expected)) < 1e-6 * p_max
    assert u.max() > 0.5                          # the loop did drive the valve
    # the PI loop holds the 100 bar step: the measured pressure within one DBC step
    # (0.005 bar) of the reference at the end
    sensors = log.channels["/rig/sensors"].payloads
    assert abs(sensors[-1]["pressure_pa"] - 100.0e5) <= 0.005e5
    assert log.channels["/rig/controller"].payloads[-1]["reference_pressure_pa"] == 100.0e5


def test_skeleton_refuses_bad_names_and_existing_articles(project):
    for bad in ("Bad-Name", "x", "1abc", "closed_centre_ehps", NAME):
        out = _rig(project, "articles", "--new", bad)
        assert out.returncode == 2
        line = out.stderr.strip()
        assert line.startswith("rig: --new: ") and "\n" not in line, line
    assert not (project / "config" / "Bad-Name").exists()


def test_an_entry_point_without_a_protocol_part_is_refused(project, tmp_path):
    module = project / "plant_models" / NAME / "__init__.py"
    text = module.read_text()
    try:
        module.write_text(text.replace("def make_plant(setup):", "def make_the_plant(setup):"))
        out = _rig(project, "replay", f"config/{NAME}/scenarios/step.toml", "--out",
                   str(tmp_path / "x.mcap"))
    finally:
        module.write_text(text)
    assert out.returncode == 2
    assert out.stderr.strip() == (f"rig: {project}/config/{NAME}/bench.toml: article.name: "
                                  f"rig_plant_models.{NAME} is not a test article's entry point: "
                                  f"it lacks make_plant (rig.config.article.PlantModule)")
    assert not (tmp_path / "x.mcap").exists()


def test_a_missing_article_names_the_known_ones(project, tmp_path):
    out = _rig(project, "replay", f"config/{NAME}/scenarios/step.toml", "--set",
               "article.name=no_such_article", "--out", str(tmp_path / "x.mcap"))
    assert out.returncode == 2
    assert "no test article 'no_such_article'" in out.stderr
    assert f"known: closed_centre_ehps, hps_variable_ratio, steering_unit_end_stop, {NAME}, " \
           f"wheel_loader_osp" in out.stderr


def test_the_project_folders_article_goes_by_its_name_there(project, tmp_path):
    """In its project folder the article is one of the known ones: listed, and replayed by
    its name (its default scenario) and by ARTICLE/NAME, as a shipped one is."""
    listed = json.loads(_rig(project, "articles", "--json").stdout)
    assert [r["article"] for r in listed] == sorted(
        ["closed_centre_ehps", "hps_variable_ratio", "steering_unit_end_stop",
         "wheel_loader_osp", NAME])
    for spec in (NAME, f"{NAME}/step"):
        out = tmp_path / (spec.replace("/", "-") + ".mcap")
        r = _rig(project, "replay", spec, "--out", str(out))
        assert r.returncode == 0, r.stderr
        assert read_log(out).metadata["rig.run"]["article"] == NAME
    # elsewhere it is not known: the folder is the project's, not the installation's
    r = _rig(tmp_path, "replay", NAME, "--out", str(tmp_path / "elsewhere.mcap"))
    assert r.returncode == 2 and f"no article {NAME!r}" in r.stderr


def _in_child(code, cwd):
    """Run code in a child interpreter (add_project changes the packages' search path of
    the process it runs in), its one-line result."""
    r = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_a_project_adds_only_articles_the_installation_lacks(project, tmp_path):
    """A folder laid out as a project whose articles are all installed ones (a checkout
    beside an installed rig) adds nothing; one that also has an article of an installed
    name is refused, naming it (the installed package would run, not the project's)."""
    probe = ("import json, rig_plant_models\nfrom rig.config.articles import add_project, "
             "known_articles\nfrom rig.errors import RigInputError\ntry:\n"
             "    add_project('.')\n    print(json.dumps([len(rig_plant_models.__path__), "
             "known_articles()]))\nexcept RigInputError as exc:\n    print(json.dumps(str(exc)))")
    n, names = json.loads(_in_child(probe, project))
    assert n == 2 and NAME in names                  # the project's own: added
    copy = tmp_path / "checkout"
    for folder in ("plant_models", "controllers", "config"):
        shutil.copytree(ROOT / folder, copy / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))
    n, names = json.loads(_in_child(probe, copy))
    assert n == 1 and NAME not in names              # nothing the installation lacks
    for folder in ("plant_models", "controllers"):
        shutil.copytree(project / folder / NAME, copy / folder / NAME)
    refusal = json.loads(_in_child(probe, copy))
    assert "closed_centre_ehps" in refusal and "the installed package would run" in refusal


def test_a_project_articles_kernel_is_built_with_the_installed_ones(project, tmp_path):
    """A kernel in a project's article joins the compiled library: a replay in the project
    folder (of an installed article, whose kernels it loads) starts a build that sees the
    project too, so the library it makes is the one the replay loads (no fall-back to the
    JIT), and the next replay builds nothing."""
    kernel = project / "plant_models" / NAME / "doubling.py"
    kernel.write_text('from rig.kernels import compiled\n\n\n@compiled("f8(f8)")\n'
                      'def doubled(x):\n    return 2.0 * x\n')
    try:
        env = dict(os.environ, RIG_KERNEL_DIR=str(tmp_path / "kernels"))
        runs = [subprocess.run([sys.executable, "-m", "rig.cli", "replay",
                                "closed_centre_ehps/step_10deg", "--set",
                                "scenario.duration_s=0.05", "--out",
                                str(tmp_path / f"k{i}.mcap")], cwd=project, env=env,
                               capture_output=True, text=True, timeout=300) for i in (1, 2)]
    finally:
        kernel.unlink()
    assert all(r.returncode == 0 for r in runs), runs[0].stderr + runs[1].stderr
    assert "building their library" in runs[0].stderr
    assert "cannot build" not in runs[0].stderr + runs[1].stderr
    assert "compiled kernels" not in runs[1].stderr
    assert len(list((tmp_path / "kernels").glob("_rig_kernels_*"))) == 1
