"""The built wheel, installed as a lab installs it: into a fresh venv outside the checkout,
then run from an empty temporary folder, so that nothing of the checkout is found by
accident. Checks what a newcomer does first: `rig --version`, `rig articles` (the four
shipped articles), a replay of each article's default scenario by name and its summary,
`rig analyze` of the closed-centre rig, and `rig test` of a shipped plan against the
simulated plant, its run in the user's results store; and that no generic top-level
package lands in site-packages, nor anything the rig compiles (its kernel library, numba's
JIT cache).

    python tools/wheel_smoke.py dist/ehps_rig-0.2.0-py3-none-any.whl

Exit 0 when every step does what it should; otherwise the step and its output."""
import json
import os
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

INSTALLED_TOPS = {"rig", "rig_controllers", "rig_plant_models", "rig_config"}


ENV = dict(os.environ)      # with a cache of the smoke's own (main): a lab PC's first run


def step(what, argv, cwd, ok=(0,)):
    print(f"wheel smoke: {what}: {' '.join(map(str, argv))}", flush=True)
    r = subprocess.run(list(map(str, argv)), cwd=cwd, capture_output=True, text=True,
                       timeout=900, env=ENV)
    if r.returncode not in ok:
        sys.stdout.write(r.stdout[-4000:])
        sys.stderr.write(r.stderr[-4000:])
        raise SystemExit(f"wheel smoke: {what}: exit status {r.returncode}")
    return r.stdout


def station_smoke(py, rig, work):
    """The shipped station file copied out, a user added, `rig station` serving its pages
    and its vendored chart from the installed package, and a login."""
    import urllib.request
    folder = work / "station"
    folder.mkdir()
    example = step("station example", [py, "-c", "import rig_config, pathlib; print(pathlib."
                                       "Path(rig_config.__file__).parent / 'stations' / "
                                       "'example.toml')"], work).strip()
    (folder / "station.toml").write_text(Path(example).read_text())
    (folder / "daemon").mkdir(mode=0o700)
    add = subprocess.run([rig, "station", "user", "add", "users.toml", "smoke", "--role",
                          "viewer"], input="smoke-password\n", capture_output=True, text=True,
                         cwd=folder, env=ENV, timeout=120)
    if add.returncode != 0:
        raise SystemExit(f"wheel smoke: rig station user add: {add.stderr.strip()}")
    proc = subprocess.Popen([rig, "station", "--station-file", "station.toml", "--port", "0"],
                            cwd=folder, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        if "http://127.0.0.1:" not in line:
            raise SystemExit(f"wheel smoke: rig station: {line!r} {proc.stderr.read()[-500:]}")
        url = line.split()[3]
        for path, least in (("login", 500), ("static/station.js", 5000),
                            ("static/vendor/uPlot.iife.min.js", 40000)):
            with urllib.request.urlopen(url + path, timeout=30) as r:
                if r.status != 200 or len(r.read()) < least:
                    raise SystemExit(f"wheel smoke: rig station: {path} not served whole")
        req = urllib.request.Request(url + "api/login", method="POST",
                                     data=b'{"user": "smoke", "password": "smoke-password"}',
                                     headers={"Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=30) as r:
            if json.loads(r.read()).get("role") != "viewer":
                raise SystemExit("wheel smoke: rig station: the login failed")
        print("wheel smoke: rig station served its pages from the package")
    finally:
        proc.terminate()
        proc.wait(30)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not Path(argv[0]).is_file():
        raise SystemExit("usage: python tools/wheel_smoke.py WHEEL")
    wheel = Path(argv[0]).resolve()
    with tempfile.TemporaryDirectory(prefix="rig-wheel-") as tmp:
        tmp = Path(tmp)
        env_dir, work = tmp / "venv", tmp / "work"
        work.mkdir()
        # nothing built before: the kernels are compiled by the first replay, into this
        # cache, as on a lab PC that has never run the rig
        ENV.update(XDG_CACHE_HOME=str(tmp / "cache"))
        # and the user's results store, where `rig test` writes its run, in this folder too
        ENV.update(XDG_DATA_HOME=str(tmp / "data"))
        for var in ("RIG_KERNEL_DIR", "NUMBA_CACHE_DIR", "PYTHONPATH"):
            ENV.pop(var, None)
        venv.create(env_dir, with_pip=True)
        py, rig = env_dir / "bin" / "python", env_dir / "bin" / "rig"
        step("install", [py, "-m", "pip", "install", "-q", f"{wheel}[all]"], work)
        site = Path(step("site-packages", [py, "-c", "import sysconfig; "
                                                     "print(sysconfig.get_paths()['purelib'])"],
                         work).strip())
        tops = {p.name for p in site.iterdir() if (p / "__init__.py").is_file()}
        ours = {t for t in tops if t.startswith("rig") or t in ("tools", "controllers",
                                                                "plant_models", "config")}
        if ours != INSTALLED_TOPS:
            raise SystemExit(f"wheel smoke: installed packages {sorted(ours)}, expected "
                             f"{sorted(INSTALLED_TOPS)}")
        print(step("version", [rig, "--version"], work).strip())
        rows = json.loads(step("articles", [rig, "articles", "--json"], work))
        names = [r["article"] for r in rows]
        if names != ["closed_centre_ehps", "hps_variable_ratio", "steering_unit_end_stop",
                     "wheel_loader_osp"]:
            raise SystemExit(f"wheel smoke: rig articles lists {names}")
        for name in names:
            log = work / f"{name}.mcap"
            step(f"replay {name}", [rig, "replay", name, "--out", log, "--no-progress"], work)
            summary = json.loads(step(f"inspect {name}", [rig, "inspect", log, "--json"], work))
            if not summary.get("finished"):
                raise SystemExit(f"wheel smoke: {name}'s replay did not finish: {summary}")
        margins = json.loads(step("analyze", [rig, "analyze", "--bench", "closed_centre_ehps",
                                              "--json"], work))
        if not margins:
            raise SystemExit("wheel smoke: rig analyze gave no rows")
        out = work / "test-run"
        # a verdict, pass (0) or fail (1), is the plan's finding; an error (3) or a refusal
        # (2) is the install's
        step("test", [rig, "test", "steering_unit_end_stop/end_stop", "--sim", "--dut",
                      "SMOKE-1", "--out", out, "--no-progress"], work, ok=(0, 1))
        if not (out / "record.json").is_file():
            raise SystemExit(f"wheel smoke: rig test wrote no record.json in {out}")
        stored = json.loads(step("results", [rig, "results", "list", "--json"], work))
        run_id = json.loads((out / "record.json").read_text())["run_id"]
        if [r["run_id"] for r in stored] != [run_id] or \
                not (tmp / "data" / "ehps-rig" / "results.sqlite").is_file():
            raise SystemExit(f"wheel smoke: the run is not in the user's results store: "
                             f"{stored}")
        station_smoke(py, rig, work)
        if not list((tmp / "cache" / "ehps-rig" / "kernels").glob("_rig_kernels_*")):
            raise SystemExit("wheel smoke: no kernel library in the user's cache")
        ours_dirs = [site / t for t in INSTALLED_TOPS]
        built = [p for d in ours_dirs for pattern in ("_rig_kernels_*", "*.nbi", "*.nbc")
                 for p in d.rglob(pattern)]
        if built:
            raise SystemExit(f"wheel smoke: the rig wrote into site-packages: {built[0]}")
    print("wheel smoke: passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
