"""A Foxglove layout per test article, made from what its log holds: its DBC's measurements
and commands (the log's channels) and its plans' plotted signals.

    python tools/foxglove_layouts.py          # writes config/<article>/foxglove.json

The layout (foxglove-sdk's `foxglove.layouts`, Foxglove's layout format version 1), left to
right:
- the measurements, one plot per physical quantity (the unit their names end in: the
  pressures together, the angles together, ...);
- each plan step's own signals (its `plot`), one plot a step, titled by plan and step;
- the valve and load commands, and the rig's state over time (a state-transitions panel
  of /rig/commands rig_state);
- the events as Foxglove's Log panel (/rig/log), and the loop's compute time and lateness.

Every series is TOPIC.FIELD of a field the article logs, in SI units as logged.
"""
from rig.logs.fields import quantity, resolve_field, si_unit, unit_suffix


def _title(fields):
    """A measured group's title: its SI unit (the log's, which Foxglove plots) and what it
    holds."""
    unit = f"[{si_unit(fields[0])}]" if si_unit(fields[0]) else "[no unit]"
    names = ", ".join(quantity(f).replace("_", " ") for f in fields)
    return f"Measured {unit}: {names}" if len(fields) <= 4 else \
        f"Measured {unit}: {len(fields)} signals"


def plan_signals(plans, channels):
    """[(title, [TOPIC.FIELD])] of the plans' steps that name their own plot: each spec
    (TOPIC.FIELD in display units, as `rig inspect --plot` takes it) resolved to the
    logged field. plans: [(plan name, [(step name, [spec])])]."""
    fields = {c.topic: c.fields for c in channels}
    out = []
    for plan, steps in plans:
        for step, specs in steps:
            paths = []
            for spec in specs:
                topic, name = spec.rsplit(".", 1)
                full = next((t for t in (topic, f"/rig/{topic}", f"/plant/{topic}",
                                         f"/{topic}") if t in fields), None)
                found = resolve_field(fields[full], name) if full else None
                if found is None:
                    raise ValueError(f"plan {plan!r} step {step!r}: {spec!r} is no field the "
                                     f"article logs")
                paths.append(f"{full}.{found[0]}")
            if specs and (f"{plan}: {step}", paths) not in out:
                out.append((f"{plan}: {step}", paths))
    return out


def article_layout(channels, plans=()):
    """The layout (a foxglove.layouts.Layout) of an article's log channels
    (rig.logs.channels.channels_for) and plans (see plan_signals)."""
    import foxglove.layouts as fl
    by = {c.topic: c for c in channels}

    def plot(title, paths):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=p, enabled=True, timestamp_method="receiveTime")
                   for p in paths],
            show_legend=True, legend_display="floating", show_plot_values_in_legend=True,
            is_synced=True, x_axis_val="timestamp", show_x_axis_labels=True,
            show_y_axis_labels=True))
    sensors = by["/rig/sensors"]
    groups = {}
    for f in sensors.fields:
        if f != "cycle":
            groups.setdefault(unit_suffix(f) or "", []).append(f)
    measured = [plot(_title(fs), [f"/rig/sensors.{f}" for f in fs]) for fs in groups.values()]
    planned = [plot(title, paths) for title, paths in plan_signals(plans, channels)]
    commands = by["/rig/commands"]
    sent = [plot("Commands", [f"/rig/commands.{f}" for f in commands.fields
                              if f not in ("cycle", "rig_state")]),
            fl.StateTransitionsPanel(title="Rig state", config=fl.StateTransitionsConfig(
                paths=[fl.StateTransitionsSeries(value="/rig/commands.rig_state",
                                                 label="rig state",
                                                 timestamp_method="receiveTime")],
                is_synced=True))]
    watch = [fl.LogPanel(title="Events", config=fl.LogConfig(
                 topic_to_render="/rig/log", min_log_level=1, show_level=True,
                 show_date=True, show_time=True, show_name=True)),
             plot("Loop timing [s]", ["/rig/loop_timing.compute_s",
                                      "/rig/loop_timing.lateness_s"])]

    def column(panels):
        return fl.SplitContainer(direction="column",
                                 items=[fl.SplitItem(content=p) for p in panels])
    cols = [column(measured), column(sent + watch)]
    if planned:
        cols.insert(1, column(planned))
    return fl.Layout(content=fl.SplitContainer(
        direction="row", items=[fl.SplitItem(content=c, proportion=2 if i == 0 else 1)
                                for i, c in enumerate(cols)]))


def layout_paths(doc):
    """Every message path a layout's JSON (a dict) plots or renders, and its panels."""
    paths, panels = [], []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel" and isinstance(node.get("config"), dict):
                panels.append(node.get("panelType"))
                cfg = node["config"]
                paths.extend(p["value"] for p in cfg.get("paths", ()) if "value" in p)
                if "topicToRender" in cfg:
                    paths.append(cfg["topicToRender"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    walk(doc)
    return paths, panels
