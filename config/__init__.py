"""The shipped configuration: each article's bench, plant, DBC, scenarios and plans, the
sweeps, the Foxglove layout and the systemd unit. Installed as the package `rig_config` so
that the rig finds it through importlib.resources wherever it is installed
(rig.config.articles); the files themselves are read by path, as a lab's own are."""

# the article a command runs when it names none (`rig replay` with no scenario, `rig run`
# with no --bench): the heart of the rig, the closed-centre EHPS rig
DEFAULT_ARTICLE = "closed_centre_ehps"
