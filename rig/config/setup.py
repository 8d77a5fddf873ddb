"""RigSetup: everything a run needs, validated."""
import re
from os import PathLike
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from rig.canbus.codec import RigCodec
from rig.config.article import Controller, Plant, missing_parts
from rig.config.articles import (
    CONTROLLER_PACKAGE,
    PLANT_PACKAGE,
    Article,
    add_project,
    article,
    known_articles,
    project_of,
)
from rig.config.checks import check_setup
from rig.config.files import apply_overrides, read_profile_table, read_toml, validate
from rig.config.tables import IDENTIFIER, RigBench
from rig.errors import RigInputError


class RigSetup:
    """Everything a run needs, validated: the article, bench, plant, the article's table
    files, an optional scenario, the DBC codec.

    Each `--set` key lands in the file its first part names (`plant.`, `scenario.`, a table
    file's key such as `boost_curves.`; anything else is the bench file); `--set plant=FILE`
    (likewise `dbc=` and the table-file keys) names another file, relative to the working
    directory. An error caused by an override names the `--set` option, otherwise the file.
    """

    # what a run reads of the setup, set as its files are read and checked
    bench_path: Path
    file_sha256: dict[str, str]       # SHA-256 of every file read, by resolved path
    article: Article
    bench: RigBench                   # the article's bench model: a RigBench with its tables
    dbc_path: Path
    plant_path: Path
    plant: Any                        # the article's plant model
    tables: dict[str, dict[str, Any]]  # the article's table files, by bench key
    table_paths: dict[str, Path]
    scenario: Any                     # the article's scenario model, or None
    scenario_path: Path | None
    scenario_table: tuple[list[float], list[float]] | None
    overrides: dict[str, Any]         # the --set overrides, as given
    codec: RigCodec
    sensor_signals: dict[str, tuple[Any, ...]]    # signal_info of every sensor signal
    bus_load: float
    bus_load_rows: list[Any]
    transport_delay_s: float
    bench_io_frame: Any               # the bench's safety frame (rig.canbus.codec), or None
    bench_io_timeout_s: float | None

    def __init__(self, bench_path: str | PathLike[str],
                 scenario_path: str | PathLike[str] | None = None,
                 overrides: dict[tuple[str, ...], Any] | None = None) -> None:
        overrides = dict(overrides or {})
        self._overridden = {k: ".".join(k) for k in overrides}
        self.bench_path = Path(bench_path)
        # SHA-256 of every configuration file this setup was read from, by resolved path
        # (traceability: a test record and every log name the exact files)
        self.file_sha256: dict[str, str] = {}
        bench_doc = read_toml(self.bench_path, digests=self.file_sha256)
        name = bench_doc.get("article", {}).get("name") if isinstance(
            bench_doc.get("article"), dict) else None
        if ("article", "name") in overrides:
            name = overrides[("article", "name")]
        if not isinstance(name, str) or not re.fullmatch(IDENTIFIER, name):
            self.refuse(("article", "name"), "article.name: the bench file must name its test "
                        f"article (one of {', '.join(known_articles())})")
        add_project(project_of(self.bench_path))
        self.article = article(name, str(self._set_name(("article", "name")) or self.bench_path))
        own_files = ("plant", "scenario") + tuple(self.article.table_files)
        bench_over = {k: v for k, v in overrides.items() if k[0] not in own_files or len(k) == 1}
        applied = apply_overrides(bench_doc, bench_over, ())
        self.bench = validate(self.article.bench_model, bench_doc, self.bench_path, applied)
        base = self.bench_path.parent
        self.dbc_path = self._file_ref("dbc", base)
        self.plant_path = self._file_ref("plant", base)
        plant_doc = read_toml(self.plant_path, self._set_name(("plant",)), self.file_sha256)
        applied = apply_overrides(plant_doc, overrides, ("plant",))
        self.plant = validate(self.article.plant_model, plant_doc, self.plant_path, applied)
        self.tables, self.table_paths = {}, {}
        for key, (_, model) in self.article.table_files.items():
            self.tables[key], self.table_paths[key] = self._read_tables(key, model, base, overrides)
        self.scenario = None
        self.scenario_path = None
        self.scenario_table = None
        if scenario_path is not None:
            self.scenario_path = Path(scenario_path)
            doc = read_toml(self.scenario_path, digests=self.file_sha256)
            applied = apply_overrides(doc, overrides, ("scenario",))
            try:
                self.scenario = validate(self.article.scenario_model, doc, self.scenario_path,
                                          applied)
            except RigInputError:
                self._check_scenario_article(doc, self.scenario_path)      # another article's: say so
                raise
            prof = getattr(self.scenario, "profile", None)
            if getattr(prof, "kind", None) == "table":
                self.scenario_table = read_profile_table(self)
        unknown = [".".join(k) for k in overrides if k[0] in ("scenario",) and scenario_path is None]
        if unknown:
            raise RigInputError("--set", f"{unknown[0]}: no scenario in this run")
        self.overrides = {".".join(k): v for k, v in overrides.items()}
        check_setup(self)

    def _read_tables(self, key: str, model: type[BaseModel], base: Path,
                     overrides: dict[tuple[str, ...], Any]) -> tuple[dict[str, Any], Path]:
        """A table file of the article: every top-level table validated by `model`."""
        path = self._file_ref(key, base)
        doc = read_toml(path, self._set_name((key,)), self.file_sha256)
        applied = apply_overrides(doc, overrides, (key,))
        out = {}
        for name, table in doc.items():
            if not isinstance(table, dict):
                # a --set that replaced the table is named, not the file it was in
                source = f"--set {applied[(name,)]}" if (name,) in applied else path
                raise RigInputError(source, f"{name!r} must be a table")
            sub = {k[1:]: v for k, v in applied.items() if k[0] == name}
            out[name] = validate(model, table, path, sub, prefix=(name,))
        return out, path

    # -- where a value came from -----------------------------------------------------
    def _set_name(self, key: tuple[str, ...]) -> str | None:
        name = self._overridden.get(key)
        return f"--set {name}" if name else None

    def _file_ref(self, key: str, base: Path) -> Path:
        """The path a bench file key names: relative to the bench file, or to the working
        directory when it comes from --set."""
        value = getattr(self.bench, key)
        path = Path(value) if self._set_name((key,)) else base / value
        return path.resolve()

    def _check_scenario_article(self, doc: dict[str, Any], path: Path) -> None:
        """A scenario (at path) that this article's schema refuses and that was written for
        another article (it lies in that article's folder, or its tables are that
        article's) is refused as such, not by the schema's error."""
        own = set(self.article.scenario_model.model_fields)
        folder = path.resolve().parent
        home = folder.parent.name if folder.name == "scenarios" else None
        if home in known_articles() and home != self.article.name:
            raise RigInputError(path, f"this scenario is for article {home}, "
                                f"and the bench is for {self.article.name}")
        if not set(doc) <= own:
            for other in known_articles():
                if other == self.article.name:
                    continue
                try:
                    fields = set(article(other, "scenario").scenario_model.model_fields)
                except RigInputError:
                    continue
                if set(doc) <= fields:
                    raise RigInputError(path, f"this scenario is for article "
                                        f"{other}, and the bench is for {self.article.name}")

    def refuse(self, keys: Any, problem: str, path: str | PathLike[str] | None = None) -> None:
        """Raise for a problem involving these keys (tuples as --set spells them; bench keys
        without prefix): the --set option if one of them was overridden, else the file."""
        if keys and isinstance(keys[0], str):
            keys = (keys,)
        for k in keys:
            k = tuple(k)
            for over, name in self._overridden.items():   # the key, a table above or below it
                n = min(len(k), len(over))
                if k[:n] == over[:n]:
                    raise RigInputError(f"--set {name}", problem)
        raise RigInputError(path or self.bench_path, problem)

    # -- checks every article gets -----------------------------------------------------
    def require_below_nyquist(self, keys: list[tuple[str, str]] | tuple[tuple[str, str], ...]) -> None:
        """Each (section, key) of the bench, a frequency in Hz, below the loop's Nyquist."""
        nyquist = 0.5 * self.bench.loop.rate_hz
        for section, key in keys:
            value = getattr(getattr(self.bench, section), key)
            if value >= nyquist:
                self.refuse(((section, key), ("loop", "rate_hz")),
                            f"{section}.{key} = {value:g} Hz is not below the loop's Nyquist "
                            f"frequency {nyquist:g} Hz (loop.rate_hz = {self.bench.loop.rate_hz:g})")

    def signal_info(self, name: str) -> tuple[Any, ...] | None:
        """(SI key, DBC signal name, DBC unit, SI per DBC unit, min SI, max SI) of a signal,
        or None."""
        return self.sensor_signals.get(name)

    def require_in_signal_range(self, name: str, value: float, cfg_key: tuple[str, ...],
                                what: str) -> None:
        """value (SI) of signal `name` must lie within its DBC range: a limit outside it
        never trips (the value saturates first); a plant value outside it is clipped."""
        info = self.signal_info(name)
        if info is None:
            return
        _, sig, unit, factor, lo, hi = info
        if not lo <= value <= hi:
            self.refuse((cfg_key, ("dbc",)),
                        f"{what} ({value / factor:g} {unit}) lies outside the DBC range "
                        f"[{lo / factor:g}|{hi / factor:g}] of signal {sig} in "
                        f"{self.dbc_path.name}")

    # -- construction ------------------------------------------------------------------
    @property
    def period_s(self) -> float:
        return 1.0 / self.bench.loop.rate_hz

    @property
    def article_name(self) -> str:
        return self.article.name

    @property
    def measurements(self) -> tuple[str, ...]:
        return tuple(self.bench.article.measurements)

    @property
    def command_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.bench.article.commands)

    @property
    def rig_rx_frames(self) -> list[Any]:
        """The frames the rig computer receives: the plant's (sensors) and the bench safety
        controller's, if the bench has one."""
        frames: list[Any] = self.codec.sent_by("PLANT")
        return frames + [self.bench_io_frame] if self.bench_io_frame is not None else frames

    @property
    def safe_commands(self) -> tuple[float, ...]:
        return tuple(float(c.safe) for c in self.bench.article.commands)

    def make_controller(self) -> Controller:
        ctrl: Controller = self.article.controller.make_controller(self)
        missing = missing_parts(ctrl, Controller)
        if missing:
            self.refuse(("article", "name"), f"article.name: {CONTROLLER_PACKAGE}.{self.article.name}"
                        f".make_controller gives an object without {missing[0]} "
                        f"(rig.config.article.Controller)")
        declared = tuple(self.bench.article.internals)
        if tuple(ctrl.INTERNALS) != declared:
            self.refuse(("article", "internals"),
                        f"article.internals must list the controller's internals in its order: "
                        f"{', '.join(ctrl.INTERNALS)}")
        return ctrl

    def make_plant(self) -> Plant:
        plant: Plant = self.article.plant.make_plant(self)
        missing = missing_parts(plant, Plant)
        if missing:
            self.refuse(("article", "name"), f"article.name: {PLANT_PACKAGE}.{self.article.name}"
                        f".make_plant gives an object without {missing[0]} "
                        f"(rig.config.article.Plant)")
        missing = [n for n in self.bench.article.measurements if n not in plant.SENSORS]
        if missing:
            self.refuse(("article", "measurements"), f"article.measurements: the plant does "
                        f"not produce {missing[0]} (it produces {', '.join(plant.SENSORS)})")
        unknown = [c for c in self.command_names if c not in plant.COMMANDS]
        if unknown:
            self.refuse(("article", "commands"), f"article.commands: the plant takes no "
                        f"{unknown[0]} (it takes {', '.join(plant.COMMANDS)})")
        return plant

    def documents(self) -> dict[str, str]:
        """The run's full configuration as text, for the log's metadata."""
        docs = {"bench.toml": self.bench.model_dump_json(),
                "plant.toml": self.plant.model_dump_json()}
        for key, (default, _) in self.article.table_files.items():
            docs[default] = "{" + ",".join(f'"{k}":{v.model_dump_json()}'
                                           for k, v in self.tables[key].items()) + "}"
        docs["overrides"] = repr(self.overrides)
        docs["dbc"] = self.codec.text
        if self.scenario:
            docs["scenario.toml"] = self.scenario.model_dump_json()
        return docs
