"""The units the rig converts at its edges: SI inside, these where a file or a person speaks
otherwise. A value in a unit is multiplied by it on the way in (`60 * BAR` is 6e6 Pa) and
divided on the way out (`p / BAR` is bar)."""
import math

BAR = 1.0e5                    # Pa per bar
DEG = math.pi / 180.0          # rad per degree
RPM = 2.0 * math.pi / 60.0     # rad/s per revolution per minute
