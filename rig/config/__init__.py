"""Configuration: TOML files validated on load, `--set key=value` overrides, and the test
article they describe.

A bench file (config/<article>/bench.toml) names its article in `[article]`: the plant
module `plant_models.<name>` and the controller module `controllers.<name>`, chosen by that
string as python-can chooses an interface, and the article's interface in data: the
measurements it reads, the commands it writes (range and safe value), the internals it
logs, derived signals. The rig's own tables (can, loop, limits, realtime, log) are the same
for every article; the article's modules add their own tables (BENCH_SECTIONS, PLANT_CONFIG,
TABLE_FILES, SCENARIO_SECTIONS) and checks. Files: the bench file names the DBC, the plant
parameters and the article's table files (paths relative to it); a scenario gives the
driver's or steering robot's profile and duration.

A bad file is refused with one message naming the file (or the `--set` option), the key and
what was expected. `--set` addresses keys as `can.bitrate=500000`,
`controller.prefilter=lowpass`, `plant.mechanics.column_friction_nm=0`,
`boost_curves.flat.closing_torque_nm=3`, `scenario.duration_s=2`.
"""

from rig.config.articles import (
                                 SHIPPED_CONFIG,
                                 Article,
                                 article_folder,
                                 article_of_scenario,
                                 default_article,
                                 default_bench,
                                 default_scenario,
                                 known_articles,
                                 resolve_scenario,
)
from rig.config.checks import SIMULATED_INTERFACES, safety_controller_line
from rig.config.files import parse_overrides
from rig.config.setup import RigSetup
from rig.config.tables import (
                                 MAX_BUS_LOAD,
                                 ArticleSection,
                                 BenchEvents,
                                 CalibrationSection,
                                 CanSection,
                                 LimitsSection,
                                 LogSection,
                                 LoopSection,
                                 OperatorSection,
                                 RealtimeSection,
                                 RigBench,
                                 ScenarioBase,
)

__all__ = ["Article", "ArticleSection", "BenchEvents", "CalibrationSection", "CanSection",
           "LimitsSection", "LogSection", "LoopSection", "MAX_BUS_LOAD", "OperatorSection",
           "RealtimeSection", "RigBench", "RigSetup", "SIMULATED_INTERFACES", "ScenarioBase",
           "article_of_scenario", "default_bench", "default_scenario", "known_articles",
           "parse_overrides", "resolve_scenario", "safety_controller_line", "SHIPPED_CONFIG",
           "article_folder", "default_article"]
