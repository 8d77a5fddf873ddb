"""Reading a run's files: TOML documents with the SHA-256 of the bytes parsed, `--set`
overrides applied to them, pydantic validation with one-line errors that name the file or
the option, and a scenario's CSV profile table."""
import csv
import hashlib
import math
import tomllib
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from rig.config.schema import MAX_WHEEL_DEG
from rig.errors import RigInputError, toml_problem
from rig.units import DEG

if TYPE_CHECKING:
    from pydantic import BaseModel

    from rig.config.setup import RigSetup

Overrides = dict[tuple[str, ...], Any]     # {('controller', 'prefilter'): 'lowpass'}


def parse_overrides(items: list[str] | tuple[str, ...] | None) -> Overrides:
    """['a.b=1', ...] -> {('a', 'b'): 1}; values are TOML literals, bare words are strings."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise RigInputError("--set", f"{item!r} is not key=value")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key or any(not part for part in key.split(".")):
            raise RigInputError("--set", f"{item!r} has an empty key")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        except (ValueError, RecursionError) as exc:     # an integer past 4300 digits; depth
            raise RigInputError("--set", f"{key}: {toml_problem(exc)}") from None
        out[tuple(key.split("."))] = value
    return out


def read_toml(path: str | PathLike[str], source: str | None = None,
              digests: dict[str, str] | None = None) -> dict[str, Any]:
    """A TOML file as a dict; source names who asked for it (a --set option) in errors;
    digests (a dict), where given, gets the SHA-256 of the very bytes parsed, by path."""
    path = Path(path)
    where = f"{source}: {path}" if source else path
    if not path.exists():
        raise RigInputError(where, "file not found")
    if not path.is_file():
        raise RigInputError(where, "not a regular file")
    try:
        with path.open("rb") as fh:
            raw = fh.read()
        doc = tomllib.loads(raw.decode())
        if digests is not None:
            digests[str(path.resolve())] = hashlib.sha256(raw).hexdigest()
        return doc
    except tomllib.TOMLDecodeError as exc:
        raise RigInputError(where, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:               # (a ValueError: before that clause)
        raise RigInputError(where, f"not valid TOML: not UTF-8 text (byte {exc.start})") \
            from None
    except (ValueError, RecursionError) as exc:     # an integer past 4300 digits; depth
        raise RigInputError(where, f"not valid TOML: {toml_problem(exc)}") from None
    except OSError as exc:
        raise RigInputError(where, f"cannot read: {exc.strerror}") from None


def apply_overrides(doc: dict[str, Any], overrides: Overrides,
                    prefix: tuple[str, ...]) -> dict[tuple[str, ...], str]:
    """Apply the overrides whose key starts with prefix; returns the keys applied."""
    applied = {}
    for key, value in overrides.items():
        if key[:len(prefix)] != prefix:
            continue
        rest = key[len(prefix):]
        if not rest:
            continue
        node = doc
        for part in rest[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise RigInputError("--set", f"{'.'.join(key)}: {part} is not a table")
            node = nxt
        node[rest[-1]] = value
        applied[rest] = ".".join(key)
    return applied


def validate(model: "type[BaseModel]", doc: dict[str, Any], path: str | PathLike[str],
             applied: dict[tuple[str, ...], str], prefix: tuple[str, ...] = ()) -> Any:
    """Validate doc; applied: {key within doc: --set name} of the overrides in it; prefix:
    where doc sits in its file (for the message)."""
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        # an unknown key first: a misspelt key is also a missing one, and the misspelling is
        # the cause to name
        errs = exc.errors()
        err = next((e for e in errs if e["type"] == "extra_forbidden"), errs[0])
        loc = tuple(str(p) for p in err["loc"])
        key = ".".join(prefix + loc) or "(top level)"
        if err["type"] == "extra_forbidden":
            problem = f"unknown key {key!r}"
        elif err["type"] == "missing":
            problem = f"missing key {key!r}"
        else:
            got = repr(err.get("input"))
            problem = f"{key}: {err['msg']} (got {got if len(got) <= 60 else got[:57] + '...'})"
        source = path
        for k, name in applied.items():
            n = min(len(k), len(loc))
            if n and loc[:n] == k[:n]:
                source = f"--set {name}"
        more = len(exc.errors()) - 1
        raise RigInputError(source, problem + (f" (and {more} more)" if more else "")) from None


def read_profile_table(setup: "RigSetup") -> tuple[list[float], list[float]]:
    """The (time_s, angle_rad) rows of a scenario's table profile, with their file's SHA-256
    recorded in setup.file_sha256."""
    prof = setup.scenario.profile
    scenario_path = setup.scenario_path
    if scenario_path is None:
        raise ValueError("a table profile needs its scenario's path")
    if not prof.file:
        raise RigInputError(scenario_path, "profile.file: a table profile needs a CSV file")
    path = (scenario_path.parent / prof.file).resolve()
    if not path.is_file():
        raise RigInputError(path, "scenario table file not found (or not a regular file)")
    ts, angles = [], []
    try:
        setup.file_sha256[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or not {"time_s", "angle_deg"} <= set(reader.fieldnames):
                raise RigInputError(path, "needs the columns time_s and angle_deg")
            for line, row in enumerate(reader, start=2):
                try:
                    t, a = float(row["time_s"]), float(row["angle_deg"])
                except (TypeError, ValueError):
                    raise RigInputError(path, f"line {line}: not a number") from None
                if not (math.isfinite(t) and math.isfinite(a)):
                    raise RigInputError(path, f"line {line}: not a finite number")
                if not (0.0 <= t <= 86400.0 and abs(a) <= MAX_WHEEL_DEG):
                    raise RigInputError(path, f"line {line}: time_s must lie in [0, 86400] "
                                              f"and |angle_deg| <= {MAX_WHEEL_DEG:g}")
                ts.append(t)
                angles.append(a * DEG)
    except UnicodeDecodeError:
        raise RigInputError(path, "not a text CSV file") from None
    except csv.Error as exc:
        raise RigInputError(path, f"not a CSV table: {exc}") from None
    except OSError as exc:
        raise RigInputError(path, f"cannot read: {exc.strerror}") from None
    if len(ts) < 2 or any(b <= a for a, b in zip(ts, ts[1:])):
        raise RigInputError(path, "needs at least two rows with increasing time_s")
    return ts, angles

