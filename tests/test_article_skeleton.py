"""A new test article's skeleton (`rig articles --new NAME`) and the article protocol
(rig.config.article): the skeleton loads and replays in a project folder of its own, its plant follows
the first-order law evaluated independently (scipy's zero-order-hold discretisation of
p_max / (tau s + 1)), its PI loop settles on the reference; an entry point that lacks a
part of the protocol is refused with one line naming it."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.signal import cont2discrete

from rig.logs.reader import read_log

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
