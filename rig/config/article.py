"""The test-article protocol: what the rig needs of an article's two packages.

A test article is `plant_models/<name>/` and `controllers/<name>/`, each a package whose
`__init__` is the entry point; the rig finds both by the name in bench.toml's
`[article] name`, as python-can finds an interface by its string, and knows nothing else
of them. What each entry point must provide is written once here, as `typing.Protocol`
classes, and checked when the article is loaded (`missing_parts`): a module that lacks a
part is refused with one line naming the module and the part.

The objects the entry points make (`make_plant(setup)`, `make_controller(setup)`) are
checked the same way when they are made (rig.config.RigSetup), before any cycle runs.
"""
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from pydantic import BaseModel

    from rig.config.setup import RigSetup


class PlantModule(Protocol):
    """plant_models/<name>/__init__.py."""

    PLANT_CONFIG: type["BaseModel"]   # pydantic schema of plant.toml
    SCENARIO_SECTIONS: dict[str, type["BaseModel"]]   # {table: schema} of the scenario's own
    # (and, optionally, OPTIONAL_SCENARIO_SECTIONS: the tables a scenario may leave out)

    def check(self, setup: "RigSetup") -> None:
        """Cross-field sense of the plant's configuration (setup.refuse on a problem)."""

    def make_plant(self, setup: "RigSetup") -> "Plant":
        """The simulated plant for this setup."""

    # optional: TABLE_FILES {bench key: (default file name, schema)} for further files the
    # bench names; substep_s(setup) where the plant's substep is not plant.toml's
    # [simulation] substep_s


class Plant(Protocol):
    """What make_plant returns: a fixed-step plant stepped once per control period."""

    COMMANDS: Sequence[str]        # the command names it takes, in order
    SENSORS: Sequence[str]         # the measurement names it produces, a prefix of TRUTH
    TRUTH: Sequence[str]           # everything logged on /plant/truth
    cycles: int                    # periods of the scenario's profile

    def outputs(self) -> Sequence[float]:
        """The present outputs (TRUTH order), before the first step."""

    def step(self, commands: Sequence[float], k: int,
             split: tuple[Sequence[float], int] | None = None) -> list[float]:
        """Integrate period k (the profile repeated past its end); split = (earlier
        commands, n): the period's first n substeps still under the earlier commands (the
        bench's transport delay in replays). Returns the outputs at the period's end."""

    # optional: oil_ledger() -> {slot: m^3}, the oil through each port and each volume's
    # stored, unstored and cavitated oil since the start (its kernel's Ledger layout)


class ControllerModule(Protocol):
    """controllers/<name>/__init__.py."""

    BENCH_SECTIONS: dict[str, type["BaseModel"]]   # {table: schema with defaults} of bench.toml

    def check(self, setup: "RigSetup") -> None:
        """Cross-field sense of the controller's tables (setup.refuse on a problem)."""

    def make_controller(self, setup: "RigSetup") -> "Controller":
        """The rig computer's controller for this setup."""

    # optional: DRIVES_PROFILE = True where the controller drives the scenario's profile
    # itself (a steering robot), so that a scenario runs on the bench unattended; without
    # it the profile is the operator's part, shown as an instruction (rig.bench.runner)


# What either package may declare besides (each optional, each named so that nothing of it
# is imported until it is used: "module:function"):
#   MEASURES = {name: rig.studies.measures.Measure}   measures of a run, for plans and sweeps
#   ANALYSIS = "module:function"    `rig analyze`: function(setup, args) -> exit status
#   PLOTS = {name: "module:function"}   `rig inspect LOG --NAME PNG`: function(log, png)
# and the article's configuration folder names its default scenario (bench.toml
# [article] default_scenario).


class Controller(Protocol):
    """What make_controller returns: one step per control period."""

    INTERNALS: Sequence[str]       # names of the internals it logs, in order
    internals: Sequence[Any]       # their values after the last step

    def reset(self) -> None:
        """Back to the initial state (on arming)."""

    def step(self, measurements: dict[str, float]) -> Sequence[float]:
        """Measurements by name in; commands in the article's command order out."""

    # optional: mode_code (int, for the status frame; 0 if absent)


def protocol_parts(protocol: type) -> list[str]:
    """The names a protocol requires: its annotated attributes and its methods."""
    names = list(getattr(protocol, "__annotations__", {}))
    names += [n for n, v in vars(protocol).items() if callable(v) and not n.startswith("_")]
    return names


def missing_parts(obj: object, protocol: type) -> list[str]:
    """The parts of `protocol` that `obj` (a module or an object) lacks, in the protocol's
    order."""
    return [n for n in protocol_parts(protocol) if not hasattr(obj, n)]
