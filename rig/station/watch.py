"""A bench as the station sees it: its daemon's status asked through the control socket a
few times a second (as `rig ctl status` asks it), the last minute of its values kept in
display units, and its requests sent on behalf of the station's web user.

The station asks once per period whoever watches: a second browser costs the daemon
nothing more. The loop answers a status between two cycles with a copy of its last
measurements (a few floats); that is all it pays for a station (benchmarks/station_load.py
measures it).
"""
import collections
import time
from pathlib import Path

from rig.bench.control_client import DaemonTimeout, send_request
from rig.bench.control_socket import SOCKET_NAME
from rig.errors import RigInputError, one_line
from rig.logs.fields import display_unit, quantity

POLL_PERIOD_S = 0.2          # 5 Hz: a live plot a person reads, not a scope
WINDOW_S = 60.0              # the live plot's minute
STATUS_TTL_S = 0.5           # a status the loop has not answered by then is not wanted
REQUEST_TTL_S = 2.0          # an operator's request: the daemon's default time to live


def series_of(values):
    """[(name, label, unit, factor)] of a status's values, in display units (bar, deg, mm)."""
    out = []
    for name in values:
        factor, unit = display_unit(name)
        out.append((name, quantity(name).replace("_", " "), unit, factor))
    return out


class BenchWatch:
    """One bench's daemon, watched. request: rig.bench.control_client.send_request (a test
    may count what reaches the socket); clock: wall seconds for the plot's time axis."""

    def __init__(self, bench, station_name, request=send_request, clock=time.time):
        self.bench = bench
        self.station_name = station_name
        self._request = request
        self.clock = clock
        self.status = {"ok": False, "daemon": "not asked yet"}
        self.series = []
        self.points = collections.deque(maxlen=int(WINDOW_S / POLL_PERIOD_S))
        self.asked = 0
        # while a plan runs on the bench, its step's daemon answers in the run's folder
        self.socket_dir = None

    @property
    def socket(self):
        return Path(self.socket_dir or self.bench.control_dir) / SOCKET_NAME

    def daemon_answers(self):
        """Whether the bench's own daemon (rig run) answers on its socket now."""
        try:
            self._request(Path(self.bench.control_dir) / SOCKET_NAME, "status", STATUS_TTL_S,
                          self.bench.daemon_user)
            return True
        except (RigInputError, DaemonTimeout, OSError):
            return False

    def poll(self):
        """Ask the daemon's status once; keep it, and its values as the plot's next point."""
        self.asked += 1
        try:
            reply = self._request(self.socket, "status", STATUS_TTL_S, self.bench.daemon_user)
        except (RigInputError, DaemonTimeout, OSError) as exc:
            self.status = {"ok": False, "daemon": "absent", "error": one_line(str(exc))}
            # no values shown that no daemon vouches for now
            self.series = []
            self.points.clear()
            return
        values = reply.pop("values", {})
        names = list(values)
        if [s[0] for s in self.series] != names:
            self.series = series_of(values)
            self.points.clear()
        self.points.append([self.clock()] + [values[n] * f for n, _, _, f in self.series])
        self.status = dict(reply, daemon="answers")

    def send(self, word, user):
        """An operator's request for a web user; the daemon's reply, or why none came."""
        try:
            return self._request(self.socket, word, REQUEST_TTL_S, self.bench.daemon_user,
                                 for_=f"{user} at station {self.station_name}")
        except DaemonTimeout as exc:
            return {"ok": False, "request": word, "error": one_line(str(exc))}
        except (RigInputError, OSError) as exc:
            return {"ok": False, "request": word, "error": one_line(str(exc))}

    def run(self, stop):
        """Poll until stop (a threading.Event) is set, on the period's grid."""
        t = time.monotonic()
        while not stop.is_set():
            self.poll()
            t += POLL_PERIOD_S
            wait = t - time.monotonic()
            if wait < 0:                      # a slow daemon: the next poll now, no burst
                t = time.monotonic()
                wait = 0.0
            stop.wait(wait)

    def snapshot(self, since=None):
        """What a page shows: the status, the series and the points after `since` (a time
        of the last point it has; None: all of them)."""
        pts = [p for p in self.points if since is None or p[0] > since]
        return {"name": self.bench.name, "sim": self.bench.sim, "status": self.status,
                "series": [{"name": n, "label": lab, "unit": u} for n, lab, u, _ in self.series],
                "points": pts}
