"""The layers point one way, and the distribution installs what the folders hold.

- rig/ (the generic rig) imports nothing above it: no article package (rig_plant_models,
  rig_controllers: an article is reached through rig.config.articles, by name), no
  repository script (tools, benchmarks, tests). An article's packages import no script.
  No module imports the article packages under their folders' names (controllers,
  plant_models): they install as rig_controllers and rig_plant_models.
- No article's name in rig/'s code (docstrings and comments aside): what is an article's,
  the article declares.
- pyproject.toml's package list is the folders' (a folder left out would be missing from
  the wheel), read with tomllib alone.
"""
import ast
import tomllib

import pytest

from tests.conftest import ROOT

UPWARD = ("rig_plant_models", "rig_controllers", "tools", "benchmarks", "tests")
FOLDER_NAMES = ("controllers", "plant_models", "config")
ARTICLES = sorted(p.name for p in (ROOT / "config").iterdir()
                  if (p / "bench.toml").is_file())


def sources(folder):
    return sorted(p for p in (ROOT / folder).rglob("*.py") if "__pycache__" not in p.parts)


def imported(path):
    """(line, module) of every import in a file, at any depth (inside functions too)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
    return out


def top(module):
    return module.split(".")[0]


def test_the_article_list_is_the_shipped_one():
    assert ARTICLES == ["closed_centre_ehps", "hps_variable_ratio", "steering_unit_end_stop",
                        "wheel_loader_osp"]


@pytest.mark.parametrize("folder,forbidden", [
    ("rig", UPWARD + FOLDER_NAMES),
    ("controllers", ("tools", "benchmarks", "tests") + FOLDER_NAMES),
    ("plant_models", ("tools", "benchmarks", "tests") + FOLDER_NAMES),
])
def test_no_import_points_upward(folder, forbidden):
    wrong = [f"{p.relative_to(ROOT)}:{line}: imports {m}"
             for p in sources(folder) for line, m in imported(p) if top(m) in forbidden]
    assert not wrong, "\n".join(wrong)


def test_scripts_import_the_article_packages_by_their_installed_names():
    wrong = [f"{p.relative_to(ROOT)}:{line}: imports {m}"
             for folder in ("tools", "benchmarks", "tests") for p in sources(folder)
             for line, m in imported(p) if top(m) in FOLDER_NAMES]
    assert not wrong, "\n".join(wrong)


def _code_strings_and_names(path):
    """(line, text) of every string constant and name in a module, its docstrings aside."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docstrings:
            yield node.lineno, node.value
        elif isinstance(node, ast.Name):
            yield node.lineno, node.id
        elif isinstance(node, ast.Attribute):
            yield node.lineno, node.attr


def test_no_article_is_named_in_the_generic_rig():
    wrong = [f"{p.relative_to(ROOT)}:{line}: {text[:60]!r}"
             for p in sources("rig") for line, text in _code_strings_and_names(p)
             if any(a in text for a in ARTICLES)]
    assert not wrong, "\n".join(wrong)


def _declared():
    doc = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    st = doc["tool"]["setuptools"]
    return set(st["packages"]), st["package-dir"]


def test_the_wheel_lists_every_folder_under_its_installed_name():
    packages, folders = _declared()
    expected = set()
    for name, folder in folders.items():
        root = ROOT / folder
        for d in [root] + sorted(p for p in root.rglob("*") if p.is_dir()):
            if "__pycache__" in d.parts:
                continue
            # a folder of data (the article template, the station's pages) is a package of
            # the wheel's too: setuptools installs every folder as one
            if folder != "config" and not (d / "__init__.py").is_file() \
                    and not any(p.is_file() for p in d.iterdir()):
                continue
            rel = d.relative_to(root)
            expected.add(".".join((name,) + rel.parts))
    assert packages == expected, (sorted(packages - expected), sorted(expected - packages))


def test_nothing_installs_under_a_generic_name():
    packages, folders = _declared()
    assert {top(p) for p in packages} == {"rig", "rig_controllers", "rig_plant_models",
                                          "rig_config"}
    assert folders == {"rig": "rig", "rig_controllers": "controllers",
                       "rig_plant_models": "plant_models", "rig_config": "config"}
