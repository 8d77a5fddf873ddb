"""Every article's commands reach the bus only through the command limits: a controller
that turns out a NaN or an infinite command mid-run (a diverging filter, a division by a
tiny parameter) puts the rig safe, and every command frame on the bus from that cycle on
carries the article's safe values; the run ends cleanly with a complete log. The loop is
the same for every article, so this is run for each of them on its default scenario, with
the article's own controller wrapped to go bad."""
import math

import pytest

from rig.config import RigSetup, default_scenario, parse_overrides
from rig.logs.reader import read_log
from rig.loop.safety import FAULT_COMMAND, SAFE
from rig.sim.replay import replay
from tests.conftest import ROOT

ARTICLES = sorted(p.parent.name for p in (ROOT / "config").glob("*/bench.toml"))
BAD_AFTER = 40           # running cycles of good commands before the first bad one


class GoesBad:
    """The article's controller, its first command replaced by `bad` from the
    BAD_AFTER+1-th running step on; everything else is the controller's own."""

    def __init__(self, inner, bad):
        self._inner, self._bad, self.steps = inner, bad, 0

    def __getattr__(self, name):
        return getattr(self._inner, name)

    def step(self, latest):
        cmd = list(self._inner.step(latest))
        self.steps += 1
        if self.steps > BAD_AFTER:
            cmd[0] = self._bad
        return cmd


def test_every_shipped_article_is_covered():
    assert ARTICLES == ["closed_centre_ehps", "hps_variable_ratio", "steering_unit_end_stop",
                        "wheel_loader_osp"]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("article", ARTICLES)
def test_a_non_finite_command_reaches_the_bus_as_the_safe_values(article, bad, tmp_path):
    bench = ROOT / "config" / article / "bench.toml"
    setup = RigSetup(bench, default_scenario(bench), parse_overrides(["scenario.duration_s=0.3"]))
    made = []
    own = setup.make_controller

    def make_controller():
        made.append(GoesBad(own(), bad))
        return made[-1]
    setup.make_controller = make_controller
    result = replay(setup, tmp_path / "run.mcap")
    assert result.final_state == "safe"
    assert made and made[0].steps == BAD_AFTER + 1      # stepped no more once it went bad

    log = read_log(tmp_path / "run.mcap", decode={"/rig/events", "/rig/commands", "/can/tx"})
    assert log.finished
    _, events = log.rows("/rig/events")
    safe = [e for e in events if e["detail"] == f"safe: {FAULT_COMMAND}"]
    assert len(safe) == 1

    names = setup.command_names
    safe_values = {c.name: c.safe for c in setup.bench.article.commands}
    _, commands = log.rows("/rig/commands")
    running = [i for i, c in enumerate(commands) if c["rig_state"] != SAFE]
    first_safe = running[-1] + 1
    assert first_safe < len(commands)
    # the cycle that went bad, and every one after it: the safe commands, logged as sent
    for c in commands[first_safe:]:
        assert [c[n] for n in names] == [safe_values[n] for n in names]

    codec = setup.codec
    command_ids = {f.frame_id for f, _ in codec.pickers("RIG", names, every_cycle_only=True)}
    t_tx, tx = log.rows("/can/tx")
    t_cmd, _ = log.rows("/rig/commands")
    checked = 0
    for t, p in zip(t_tx, tx):
        if t < t_cmd[first_safe]:
            continue
        for item in p["items"]:
            if item["id"] not in command_ids:
                continue
            frame = codec.by_id[item["id"]]
            values, _, crc_ok, out_of_range = frame.decode(bytes.fromhex(item["data"]))
            assert crc_ok and not out_of_range
            for key in frame.keys:
                if key in safe_values:
                    # the frame's resolution is its scale: the safe value to within it
                    assert values[key] == pytest.approx(safe_values[key], abs=1e-9), key
                    checked += 1
    assert checked >= len(commands) - first_safe
