"""The vocabulary of config schemas, shared by the rig's own tables and every test article's
(an article's plant and controller modules declare their tables with it, as a python-can
interface module builds on BusABC).

Every table: unknown keys refused, types strict (no "yes" for true, no true for 1, no 2.5
for an integer), numbers finite (TOML's nan and inf are refused: no key of the rig gives
infinity a meaning). Every number has a physical range; each upper bound is far beyond any
steering rig's value and only there to refuse typing errors and absurdities (1e12 for 1e2)
before they reach a plant's integrator or the codec.
"""
from pydantic import BaseModel, ConfigDict, Field


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


def span(lo, hi, default=..., *, lo_open=True):
    """A number in (lo, hi] (or [lo, hi] with lo_open=False)."""
    if lo_open:
        return Field(default, gt=lo, le=hi)
    return Field(default, ge=lo, le=hi)


def span0(hi, default=...):
    """A number in [0, hi]."""
    return span(0, hi, default, lo_open=False)


MAX_WHEEL_DEG = 1080.0      # three turns each way: beyond any steering gear's lock
