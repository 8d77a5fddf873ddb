"""What a run changed of the shipped bench's safety settings, and which way.

A plan (its steps' `set`) or a run (`--set`) may tighten a safety limit; loosening one is a
deviation, refused unless the run names its reason (`rig test --deviation "REASON"`), and
then in the record and on the report's first screen. The safety settings are the bench's
`[limits]` (timeouts, rejects, arming, per-signal limits, plausibility checks), its
`[bench_io]` (the safety controller's frame), `[operator] auto_enable` and `group` (who may
enable) and the article's command ranges and safe values.

Each setting has a direction: a longer timeout, more rejects, fewer arming cycles, a wider
signal or command range are looser; a check added is tighter, one removed looser. A change
with no direction (another fault name, another safety frame, a safe value moved, a
plausibility check altered) counts as loosening: a change nobody can call safer is treated
as a deviation. Pure: two validated bench models in, changes out.
"""
import math

TIGHTER, LOOSER = "tightened", "loosened"


def _num(shipped, effective, larger_is_looser, key):
    if shipped == effective:
        return []
    looser = (effective > shipped) == larger_is_looser
    return [(key, shipped, effective, LOOSER if looser else TIGHTER)]


def _bound(shipped, effective, key, upper):
    """A limit's min (upper=False) or max: None is no limit (the loosest)."""
    if shipped == effective:
        return []
    lo = -math.inf if not upper else math.inf
    s = lo if shipped is None else shipped
    e = lo if effective is None else effective
    looser = e > s if upper else e < s
    return [(key, shipped, effective, LOOSER if looser else TIGHTER)]


def _changed(shipped, effective, key):
    return [] if shipped == effective else [(key, shipped, effective, LOOSER)]


def _set_of(shipped, effective, key):
    """A list of checks: only added is tighter, anything removed or altered is looser."""
    s = [_plain(x) for x in shipped]
    e = [_plain(x) for x in effective]
    if s == e:
        return []
    added_only = all(x in e for x in s)
    return [(key, s, e, TIGHTER if added_only else LOOSER)]


def _plain(x):
    return x.model_dump() if hasattr(x, "model_dump") else x


def safety_changes(shipped, effective, bench_io_timeouts_s=None):
    """[(key, shipped value, effective value, "tightened" | "loosened")] of two validated
    bench models (rig.config's RigBench): the shipped file's and the run's.
    bench_io_timeouts_s: (shipped, effective) safety-frame timeouts in force (RigSetup's
    bench_io_timeout_s: the file's, or its default of 1.5 frame intervals), what the
    timeout is compared by; without them, the files' values."""
    out = []
    ls, le = shipped.limits, effective.limits
    out += _num(ls.sensor_timeout_s, le.sensor_timeout_s, True, "limits.sensor_timeout_s")
    out += _num(ls.max_consecutive_rejects, le.max_consecutive_rejects, True,
                "limits.max_consecutive_rejects")
    out += _num(ls.watchdog_s, le.watchdog_s, True, "limits.watchdog_s")
    out += _num(ls.arm_cycles, le.arm_cycles, False, "limits.arm_cycles")
    out += _set_of(ls.plausibility, le.plausibility, "limits.plausibility")
    for name in sorted(set(ls.signal) | set(le.signal)):
        key = f"limits.signal.{name}"
        s, e = ls.signal.get(name), le.signal.get(name)
        if s is None or e is None:
            out.append((key, _plain(s), _plain(e), TIGHTER if s is None else LOOSER))
            continue
        out += _bound(s.min, e.min, f"{key}.min", upper=False)
        out += _bound(s.max, e.max, f"{key}.max", upper=True)
        out += _changed(s.fault, e.fault, f"{key}.fault")
    bs, be = shipped.safety_io, effective.safety_io
    if bs is None or be is None:
        if bs != be or shipped.bench_io != effective.bench_io:
            out.append(("bench_io", _plain(shipped.bench_io), _plain(effective.bench_io),
                        TIGHTER if bs is None and be is not None else LOOSER))
    else:
        for field in ("frame", "estop", "enable"):
            out += _changed(getattr(bs, field), getattr(be, field), f"bench_io.{field}")
        out += _set_of(bs.interlocks, be.interlocks, "bench_io.interlocks")
        s, e = bench_io_timeouts_s or (bs.timeout_s, be.timeout_s)
        if s != e:
            if s is None or e is None:            # a default against a value: no direction
                out.append(("bench_io.timeout_s", s, e, LOOSER))
            else:
                out += _num(s, e, True, "bench_io.timeout_s")
    out += _num(shipped.operator.auto_enable, effective.operator.auto_enable, True,
                "operator.auto_enable")
    gs, ge = shipped.operator.group, effective.operator.group
    if gs != ge:                 # who may enable: a group named where none was is tighter
        out.append(("operator.group", gs, ge, TIGHTER if gs is None else LOOSER))
    cs = {c.name: c for c in shipped.article.commands}
    ce = {c.name: c for c in effective.article.commands}
    for name in sorted(set(cs) | set(ce)):
        key = f"article.commands.{name}"
        s, e = cs.get(name), ce.get(name)
        if s is None or e is None:
            out += _changed(_plain(s), _plain(e), key)
            continue
        out += _bound(s.min, e.min, f"{key}.min", upper=False)
        out += _bound(s.max, e.max, f"{key}.max", upper=True)
        out += _changed(s.safe, e.safe, f"{key}.safe")
    return out


def loosened(changes):
    return [c for c in changes if c[3] == LOOSER]


def value_text(value, width=60):
    """A setting's value as its TOML reads (true, a number, a table), cut at width."""
    import json
    text = "none" if value is None else json.dumps(value, separators=(", ", "="))
    return text if len(text) <= width else text[:width - 3] + "..."


def change_text(change):
    key, shipped, effective, how = change
    return f"{key} {how}: {value_text(shipped)} -> {value_text(effective)}"
