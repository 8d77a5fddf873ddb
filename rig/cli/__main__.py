"""`python -m rig.cli`: the rig command line."""
from rig.cli.main import entry

entry()
