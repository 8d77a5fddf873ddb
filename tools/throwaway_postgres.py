"""A throwaway PostgreSQL server for the results store's tests and benchmark: Debian's
`postgresql` binaries, a cluster made with initdb in a temporary folder, served on a Unix
socket in that folder only (no TCP port), removed when done.

    with ThrowawayPostgres() as pg:
        url = pg.url("ehps")         # postgresql://rig@/ehps?host=SOCKET_DIR (made)
        pg.stop(); pg.start()        # a server that goes away, and comes back

PostgreSQL will not run as root: as root the cluster belongs to the `postgres` user (made by
the Debian package), and the folder is made where that user can reach it.
"""
import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path


def postgres_bin():
    """The folder of initdb and pg_ctl, or None where PostgreSQL is not installed."""
    for cand in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if os.access(os.path.join(cand, "initdb"), os.X_OK):
            return Path(cand)
    found = shutil.which("initdb")
    return Path(found).parent if found else None


class ThrowawayPostgres:
    def __init__(self, fsync=False):
        self.fsync = fsync
        self.bin = postgres_bin()
        if self.bin is None:
            raise RuntimeError("PostgreSQL is not installed (Debian: apt-get install "
                               "postgresql)")
        self.as_user = []
        owner = None
        if os.geteuid() == 0:
            import pwd
            owner = pwd.getpwnam("postgres")
            self.as_user = ["runuser", "-u", "postgres", "--"]
        # /tmp itself: a pytest tmp_path under root's 0700 folder is out of postgres' reach
        self.dir = Path(tempfile.mkdtemp(prefix="rig-pg-", dir="/tmp"))
        if owner is not None:
            os.chown(self.dir, owner.pw_uid, owner.pw_gid)
        self.data = self.dir / "data"
        self.log = self.dir / "server.log"
        self._run("initdb", "-D", str(self.data), "-U", "rig", "-A", "trust", "-E", "UTF8",
                  "--no-sync", "--no-instructions")

    def _run(self, tool, *args):
        r = subprocess.run(self.as_user + [str(self.bin / tool), *args], capture_output=True,
                           text=True, timeout=120)
        if r.returncode:
            raise RuntimeError(f"{tool} failed: {r.stderr.strip() or r.stdout.strip()}")
        return r

    def start(self):
        # no TCP (listen_addresses ''), the socket in the cluster's folder; fsync off for
        # the tests (a test server's durability is not under test), on for a benchmark
        opts = (f"-c listen_addresses='' -k {self.dir} -c max_connections=60 "
                f"-c fsync={'on' if self.fsync else 'off'}")
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.log), "-o", opts, "-w",
                  "-t", "60", "start")
        return self

    def stop(self, mode="fast"):
        self._run("pg_ctl", "-D", str(self.data), "-m", mode, "-w", "stop")

    def ensure_running(self):
        """Start the server if it is stopped (pg_ctl status 3: not running)."""
        r = subprocess.run(self.as_user + [str(self.bin / "pg_ctl"), "-D", str(self.data),
                                           "status"], capture_output=True, timeout=60)
        if r.returncode == 3:
            self.start()

    def url(self, database="ehps"):
        """The URL of a database of this server, made if missing."""
        import psycopg
        with psycopg.connect(host=str(self.dir), user="rig", dbname="postgres",
                             autocommit=True) as conn:
            if conn.execute("SELECT 1 FROM pg_database WHERE datname = %s",
                            (database,)).fetchone() is None:
                conn.execute(f'CREATE DATABASE "{database}"')
        return f"postgresql://rig@/{database}?host={self.dir}"

    def close(self):
        try:
            self.stop("immediate")
        except RuntimeError:
            pass                                   # not running
        shutil.rmtree(self.dir, ignore_errors=True)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()
