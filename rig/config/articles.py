"""Where test articles are found, and what the rig learns of one.

An article is a plant package and a controller package of the same name, and a folder of
configuration (bench.toml, plant.toml, the DBC, scenarios, plans). The shipped articles
are the packages rig_plant_models.<name> and rig_controllers.<name> (the repository's
plant_models/ and controllers/) and the folder <name>/ of rig_config (config/), found
through importlib.resources wherever the distribution is installed. The rig finds an
article by the string in bench.toml's `[article] name`, as python-can finds an interface,
and knows nothing else of it: what an article is (its default scenario, measures,
analyses) the article declares (rig.config.article).

A lab's own article lives in a project folder laid out as the repository is
(plant_models/<name>/, controllers/<name>/, config/<name>/; `rig articles --new NAME`
writes one): a bench file in its config/<name>/ makes the rig add the folder's two
package folders to the shipped packages' __path__ (`add_project`), so that its article
loads by name beside the shipped ones, with nothing installed.
"""
import functools
import importlib
import importlib.resources
from collections.abc import Callable
from os import PathLike
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from pydantic import Field, create_model

from rig.config.article import ControllerModule, PlantModule, missing_parts
from rig.config.files import read_toml
from rig.config.tables import RigBench, ScenarioBase
from rig.errors import RigInputError

if TYPE_CHECKING:
    from rig.config.setup import RigSetup
    from rig.studies.measures import Measure

PathArg = str | PathLike[str]

PLANT_PACKAGE = "rig_plant_models"
CONTROLLER_PACKAGE = "rig_controllers"
CONFIG_PACKAGE = "rig_config"
KERNEL_PACKAGES = (PLANT_PACKAGE, CONTROLLER_PACKAGE)   # where compiled kernels are written
# a project folder's subfolder for each package
PROJECT_FOLDERS = {PLANT_PACKAGE: "plant_models", CONTROLLER_PACKAGE: "controllers",
                   CONFIG_PACKAGE: "config"}


def _shipped_config() -> Path:
    return Path(str(importlib.resources.files(CONFIG_PACKAGE)))


SHIPPED_CONFIG = _shipped_config()     # the shipped configuration folder (config/)
_projects: list[Path] = []                         # project folders added, in order


def is_project(root: PathArg) -> bool:
    """Whether a folder is laid out as a project of articles."""
    root = Path(root)
    return all((root / f).is_dir() for f in PROJECT_FOLDERS.values())


PROJECTS_ENV = "RIG_PROJECTS"   # the project folders added, for a process the rig starts


def _project_articles(root: Path) -> set[str]:
    """The articles a project folder has a package pair of."""
    found = [{p.parent.name for p in (root / PROJECT_FOLDERS[package]).glob("*/__init__.py")}
             for package in (PLANT_PACKAGE, CONTROLLER_PACKAGE)]
    return found[0] & found[1]


def add_project(root: PathArg | None) -> None:
    """Make the articles of a project folder loadable by name (see the module's docstring).
    A folder that is the installation's own (a development checkout), or one that has no
    article the installation lacks (a checkout beside an installed rig), adds nothing; one
    that has an article of an installed article's name as well as its own is refused: the
    installed package would be imported under that name, not the project's."""
    if root is None:
        return
    root = Path(root).resolve()
    if root in _projects or not is_project(root):
        return
    plant_path = importlib.import_module(PLANT_PACKAGE).__path__
    if str(root / PROJECT_FOLDERS[PLANT_PACKAGE]) in [str(Path(p).resolve())
                                                      for p in plant_path]:
        return
    own, installed = _project_articles(root), set(known_articles())
    if not own - installed:
        return
    shadowing = sorted(own & installed)
    if shadowing:
        raise RigInputError(root / PROJECT_FOLDERS[PLANT_PACKAGE] / shadowing[0],
                            f"a project's article of the installed article's name "
                            f"{shadowing[0]!r}: the installed package would run, not this "
                            f"one; rename it")
    for package, folder in PROJECT_FOLDERS.items():
        if package == CONFIG_PACKAGE:
            continue
        importlib.import_module(package).__path__.append(str(root / folder))
    _projects.append(root)


def added_projects() -> list[Path]:
    """The project folders added in this process, in order."""
    return list(_projects)


def project_of(bench_path: PathArg) -> Path | None:
    """The project folder a bench file lies in (<root>/config/<article>/bench.toml), or
    None."""
    p = Path(bench_path).resolve()
    root = p.parent.parent.parent
    return root if p.parent.parent.name == "config" and is_project(root) else None


def config_folders() -> list[Path]:
    """The folders that hold articles' configuration: the projects' config/ (newest first),
    then the shipped one."""
    return [root / "config" for root in reversed(_projects)] + [SHIPPED_CONFIG]


def known_articles() -> list[str]:
    """Names of the articles that have a package pair, shipped or in a project folder."""
    names = []
    for package in (PLANT_PACKAGE, CONTROLLER_PACKAGE):
        found = set()
        for folder in importlib.import_module(package).__path__:
            found |= {p.parent.name for p in Path(folder).glob("*/__init__.py")}
        names.append(found)
    return sorted(names[0] & names[1])


def article_folder(name: str) -> Path | None:
    """The configuration folder of an article (the first of config_folders() that has its
    bench.toml), or None."""
    for folder in config_folders():
        if (folder / name / "bench.toml").is_file():
            return folder / name
    return None


def default_bench(name: str) -> Path:
    """An article's bench file, found by its name; refused when there is none."""
    folder = article_folder(name)
    if folder is None:
        raise RigInputError(name, f"no article {name!r} with a bench.toml; known: "
                                  f"{', '.join(known_articles())}")
    return folder / "bench.toml"


def default_article() -> str:
    """The article a command runs when it is given none: the shipped configuration's
    choice (rig_config.DEFAULT_ARTICLE)."""
    name: str = importlib.import_module(CONFIG_PACKAGE).DEFAULT_ARTICLE
    return name


class Article:
    """A test article's two packages, found by name (rig_plant_models.<name>,
    rig_controllers.<name>), checked against the article protocol (rig.config.article),
    and the schemas they add."""

    name: str
    plant: ModuleType                 # rig_plant_models.<name> (rig.config.article.PlantModule)
    controller: ModuleType            # rig_controllers.<name> (ControllerModule)
    bench_model: type[RigBench]
    scenario_model: type[ScenarioBase]
    plant_model: Any                  # the plant's schema with the rig's [sensor_offsets]
    table_files: dict[str, tuple[str, Any]]
    substep_s: "Callable[[RigSetup], float]"
    robot_driven: bool
    measures: "dict[str, Measure]"
    analysis: str | None
    plots: dict[str, str]

    def __init__(self, name: str, source: str) -> None:
        self.name = name
        modules = []
        for package, protocol in ((PLANT_PACKAGE, PlantModule),
                                  (CONTROLLER_PACKAGE, ControllerModule)):
            module_name = f"{package}.{name}"
            try:
                module = importlib.import_module(module_name)
            except ModuleNotFoundError as exc:
                if exc.name not in (package, module_name):
                    raise              # the article's own import failed: a bug, not input
                raise RigInputError(source, f"article.name: no test article {name!r} (no "
                                            f"module {exc.name}); known: "
                                            f"{', '.join(known_articles())}") from None
            missing = missing_parts(module, protocol)
            if missing:
                raise RigInputError(source, f"article.name: {module_name} is not a test "
                                            f"article's entry point: it lacks {missing[0]} "
                                            f"(rig.config.article.{protocol.__name__})")
            modules.append(module)
        self.plant, self.controller = modules
        bench_fields: dict[str, Any] = {
            **{k: (m, m()) for k, m in self.controller.BENCH_SECTIONS.items()},
            **{k: (str, Field(default, min_length=1))
               for k, (default, _) in getattr(self.plant, "TABLE_FILES", {}).items()}}
        self.bench_model = create_model(f"{name}_bench", __base__=RigBench, **bench_fields)
        optional = getattr(self.plant, "OPTIONAL_SCENARIO_SECTIONS", ())
        scenario_fields: dict[str, Any] = {k: (m | None, None) if k in optional else (m, ...)
                                           for k, m in self.plant.SCENARIO_SECTIONS.items()}
        self.scenario_model = create_model(f"{name}_scenario", __base__=ScenarioBase,
                                           **scenario_fields)
        # plant.toml: the article's tables, and the rig's own [sensor_offsets] (SI, by
        # measurement: what the simulated bench's sensors add to the truth before their
        # frames go out; the tare's test object)
        self.plant_model = create_model(
            f"{name}_plant", __base__=self.plant.PLANT_CONFIG,
            sensor_offsets=(dict[str, float], Field(default_factory=dict)))
        self.table_files = getattr(self.plant, "TABLE_FILES", {})
        # the plant's integration substep: plant.toml's [simulation] substep_s, unless the
        # plant module says otherwise (substep_s(setup))
        self.substep_s = getattr(self.plant, "substep_s", _simulation_substep)
        # who drives the scenario's profile on a bench: the rig computer (a steering robot:
        # the controller says DRIVES_PROFILE = True), or an operator by hand, to whom a
        # step's instruction is shown (the simulated plant's driver stands in for them)
        self.robot_driven = bool(getattr(self.controller, "DRIVES_PROFILE", False))
        # what else the article declares (optional, in either package; see
        # rig.config.article): its measures of a run, its `rig analyze`, its log plots
        self.measures = {**getattr(self.plant, "MEASURES", {}),
                         **getattr(self.controller, "MEASURES", {})}
        self.analysis = getattr(self.controller, "ANALYSIS", None) or \
            getattr(self.plant, "ANALYSIS", None)
        self.plots = {**getattr(self.plant, "PLOTS", {}),
                      **getattr(self.controller, "PLOTS", {})}


def _simulation_substep(setup: "RigSetup") -> float:
    substep: float = setup.plant.simulation.substep_s
    return substep


@functools.cache
def article(name: str, source: str) -> Article:
    """An Article per name (its schemas are built once per process)."""
    return Article(name, source)


def article_of_scenario(scenario_path: PathArg) -> Path | None:
    """The bench file of the article folder a scenario lies in (config/<article>/scenarios/),
    or None."""
    p = Path(scenario_path).resolve()
    bench = p.parent.parent / "bench.toml"
    return bench if p.parent.name == "scenarios" and bench.is_file() else None


def default_scenario(bench_path: PathArg) -> Path:
    """The scenario a bench file names as its article's default (article.default_scenario)."""
    doc = read_toml(bench_path)
    rel = doc.get("article", {}).get("default_scenario") if isinstance(doc.get("article"),
                                                                       dict) else None
    if not isinstance(rel, str):
        raise RigInputError(bench_path, "article.default_scenario: needed when no --scenario "
                                        "is given")
    return Path(bench_path).parent / rel


def bench_of_name(spec: str, name: str, source: str) -> Path:
    """The bench file of the article `name` that a command-line `spec` names, or one line
    saying that spec is neither a file nor an article, naming the known ones."""
    known = known_articles()
    if name not in known:
        raise RigInputError(source, f"{spec!r}: no such file, and no article {name!r}; "
                                    f"known: {', '.join(known)}")
    return default_bench(name)


def _article_file(spec: str, folder: str, source: str) -> tuple[Path, Path]:
    """A file given as ARTICLE/NAME: <folder>/NAME.toml of the article's configuration
    folder."""
    name, _, stem = spec.partition("/")
    bench = bench_of_name(spec, name, source)
    path = bench.parent / folder / f"{stem}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in (bench.parent / folder).glob("*.toml"))
        raise RigInputError(source, f"{spec!r}: article {name} has no {folder[:-1]} {stem!r}; "
                                    f"known: {', '.join(known) or 'none'}")
    return bench, path


def _named(spec: str) -> bool:
    """Whether a command-line file names an article's file rather than a path: no such
    file, no .toml suffix, at most ARTICLE/NAME."""
    path = Path(spec)
    return not path.is_file() and path.suffix != ".toml" and len(path.parts) <= 2


def resolve_scenario(spec: str, source: str = "scenario") -> tuple[Path | None, Path]:
    """(bench file, scenario file) of a scenario given as a path (its bench: the one of the
    article folder it lies in, or None), as an article's name (its default scenario) or as
    ARTICLE/NAME (scenarios/NAME.toml of the article's folder)."""
    if not _named(spec):
        return article_of_scenario(spec), Path(spec)
    if "/" not in spec:
        bench = bench_of_name(spec, spec, source)
        return bench, default_scenario(bench)
    return _article_file(spec, "scenarios", source)


def resolve_sweep(spec: str, source: str = "sweep") -> Path:
    """A sweep file given as a path or as the name of a shipped sweep (sweeps/NAME.toml of
    the shipped configuration)."""
    if not _named(spec) or "/" in spec:
        return Path(spec)
    path = SHIPPED_CONFIG / "sweeps" / f"{spec}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in (SHIPPED_CONFIG / "sweeps").glob("*.toml"))
        raise RigInputError(source, f"{spec!r}: no such file, and no shipped sweep {spec!r}; "
                                    f"known: {', '.join(known)}")
    return path


def resolve_plan(spec: str, source: str = "plan") -> Path:
    """A test plan given as a path or as ARTICLE/NAME (plans/NAME.toml of the article's
    folder)."""
    if not _named(spec) or "/" not in spec:
        return Path(spec)
    return _article_file(spec, "plans", source)[1]
