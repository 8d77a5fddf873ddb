"""`rig articles --new NAME`: a new test article's skeleton, loadable and replayable as it
is: one measurement (a pressure), one command (a valve), a first-order plant and a PI
loop, in the three places an article lives (plant_models/NAME/, controllers/NAME/,
config/NAME/). The templates are in rig/article_template/; the next steering system
starts by replacing their physics and law.

Each folder is written complete under a temporary name, then renamed into place; nothing
is written when any of the three exists already.
"""
import re
import shutil
import tempfile
from pathlib import Path

from rig.errors import RigInputError

TEMPLATE_DIR = Path(__file__).resolve().parent / "article_template"
NAME_PATTERN = re.compile(r"[a-z][a-z0-9_]{1,47}")


def skeleton_files(name):
    """{path relative to the project root: text} of a new article called name."""
    def text(template):
        return (TEMPLATE_DIR / template).read_text(encoding="utf-8").replace("@NAME@", name)
    return {
        f"plant_models/{name}/__init__.py": text("plant.py.tmpl"),
        f"controllers/{name}/__init__.py": text("controller.py.tmpl"),
        f"config/{name}/bench.toml": text("bench.toml.tmpl"),
        f"config/{name}/plant.toml": text("plant.toml.tmpl"),
        f"config/{name}/{name}.dbc": text("dbc.tmpl"),
        f"config/{name}/scenarios/step.toml": text("scenario.toml.tmpl"),
    }


def create_article(name, root, known):
    """Write the skeleton of article `name` under the project root; returns the folders
    written. known: the names of the articles there are."""
    source = "--new"
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or name.endswith("_"):
        raise RigInputError(source, f"{name!r}: an article's name is a lower-case Python "
                                    f"identifier of 2-48 characters (letters, digits, _)")
    if name in known:
        raise RigInputError(source, f"{name!r}: there is such an article already")
    root = Path(root)
    files = skeleton_files(name)
    tops = sorted({Path(p).parts[0] + "/" + Path(p).parts[1] for p in files})
    for top in tops:
        if (root / top).exists():
            raise RigInputError(source, f"{name!r}: {top} exists already")
    # a package plant_models/NAME/ would shadow a shared module plant_models/NAME.py (a
    # package wins over a module of its name), and with it every article that imports it
    for top in tops:
        for shadowed in ((root / top).with_suffix(".py"), (root / top).with_suffix(".pyc")):
            if shadowed.exists():
                raise RigInputError(source, f"{name!r}: {top}.py is a shared module of every "
                                            f"article; choose another name")
    written = []
    try:
        for top in tops:
            final = root / top
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=final.parent))
            for rel, text in files.items():
                if rel.startswith(top + "/"):
                    path = tmp / rel[len(top) + 1:]
                    path.parent.mkdir(parents=True, exist_ok=True)
                    path.write_text(text, encoding="utf-8")
            tmp.rename(final)
            written.append(final)
    except BaseException:
        for final in written:
            shutil.rmtree(final, ignore_errors=True)
        for top in tops:
            for tmp in (root / top).parent.glob(f".{name}.*"):
                shutil.rmtree(tmp, ignore_errors=True)
        raise
    return written
