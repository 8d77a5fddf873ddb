"""Mutation testing of one module with cosmic-ray: every small, plausible mistake (a sign, an
operator, a comparison, a constant off by one, a condition negated, a loop that never runs)
made one at a time, and the module's tests run against each; a mutant the tests pass is a
mistake they would not notice.

    make mutate MODULE=rig/loop/safety.py              # or: python tools/mutate.py rig/loop/safety.py
    python tools/mutate.py rig/loop/safety.py --tests "tests/test_safety.py" [--out mutation]
    python tools/mutate.py rig/canbus/codec.py --recheck mutation/rig.canbus.codec.py.json

`--recheck` runs an earlier report's survivors again, against the tests as they are now
(tests written for them): the score after them, without running every mutant again.

Runs in a copy of the project (the working tree is never touched); a kernel source's
mutants run as plain Python (numba's JIT disabled: no library to rebuild or function to
compile per mutant). Two modules may run at once, each in its own copy. Prints progress,
the score (killed / run) and each surviving mutant as a diff; writes them to
OUT/<module>.json (strict JSON) and OUT/<module>.txt. Not part of the test suite: a module
takes minutes to an hour on two cores.
"""
import argparse
import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the tests that guard each module: those that exercise it directly (a mutant's run is the
# interpreter's start and these files, so each list is kept to what can notice the module)
MODULE_TESTS = {
    "rig/loop/safety.py": "tests/test_safety.py",
    # the loop one cycle at a time, and its safety parts (the operator tests' daemon runs
    # cost 10 s a mutant and exercise the same paths)
    "rig/loop/cycle.py": "tests/test_loop.py tests/test_safety.py",
    "plant_models/hydraulics.py": "tests/test_hydraulics.py tests/test_internal_laws.py "
                                  "-k 'not in_any_article'",
    # the FD frame lengths and bus load are checked in test_fidelity (its replays left out)
    "rig/canbus/codec.py": "tests/test_codec.py tests/test_fidelity.py "
                    "-k 'not fidelity or fd_frame_bits or fd_bus_load or no_fd_length'",
    "controllers/closed_centre_ehps/pressure.py": "tests/test_chamber_pressure.py "
                                                  "tests/test_internal_laws.py "
                                                  "tests/test_closed_centre_ehps.py",
    "controllers/wheel_loader_osp/active_damping.py": "tests/test_internal_laws.py "
                                                      "tests/test_wheel_loader_osp.py "
                                                      "-k 'damping or gradient'",
    "plant_models/wheel_loader_osp/comfort.py": "tests/test_internal_laws.py tests/test_wheel_loader_osp.py "
                                 "-k 'comfort or fit or wd or rms'",
    "plant_models/hps_variable_ratio/modal.py": "tests/test_internal_laws.py tests/test_hps_variable_ratio.py "
                               "-k 'modal or mac or held or modes'",
}

# cosmic-ray's operators less those that make no plausible mistake in this code: bit
# operators, %, //, ** and identity tests as replacements, a removed decorator (numba's or a
# dataclass's: fails at import, or is equivalent), and the variable replacer and inserter
EXCLUDE = [
    r"core/ReplaceBinaryOperator_.*_(BitOr|BitAnd|BitXor|LShift|RShift|Mod|FloorDiv|Pow)$",
    r"core/ReplaceBinaryOperator_(BitOr|BitAnd|BitXor|LShift|RShift)_",
    r"core/ReplaceComparisonOperator_.*_(Is|IsNot)$",
    r"core/ReplaceComparisonOperator_(Is|IsNot)_(Eq|NotEq|Lt|LtE|Gt|GtE)$",
    r"core/ReplaceUnaryOperator_.*Invert",
    r"core/ReplaceUnaryOperator_(UAdd|USub)_Not$",
    r"core/RemoveDecorator",
    r"core/Variable",
]


# one process: a mutant's tests take 3-10 s, and the suite's `-n auto` would spend more than
# that starting its workers (codec: 17 s a mutant with them, 3 s without); no test on a real
# clock (beside the mutants' work it misses deadlines and fails for that, not the mutant)
PYTEST_ARGS = "-x -q -p no:cacheprovider -n 0 -m 'not real_clock'"


def project_copy(dest):
    """The project's tracked and untracked (not ignored) files, copied to dest."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT,
                           capture_output=True, check=True).stdout.split(b"\0")
    for f in filter(None, files):
        src = ROOT / f.decode()
        if src.is_file():
            (dest / f.decode()).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / f.decode())


def config_text(module, tests, timeout_s):
    test_command = f"{sys.executable} -m pytest {PYTEST_ARGS} {tests}"
    return "\n".join([
        "[cosmic-ray]",
        f"module-path = {json.dumps(module)}",
        f"timeout = {timeout_s:.1f}",
        "excluded-modules = []",
        f"test-command = {json.dumps(test_command)}",
        "",
        "[cosmic-ray.distributor]",
        'name = "local"',
        "",
        "[cosmic-ray.filters.operators-filter]",
        "exclude-operators = [" + ", ".join(json.dumps(e) for e in EXCLUDE) + "]",
        ""])


def results(db_path):
    """[(job_id, operator, line, outcome, test_outcome, diff)] from the session database."""
    con = sqlite3.connect(db_path)
    try:
        rows = con.execute(
            "SELECT m.job_id, m.operator_name, m.start_pos_row, r.worker_outcome, "
            "r.test_outcome, r.diff FROM mutation_specs m LEFT JOIN work_results r "
            "ON m.job_id = r.job_id ORDER BY m.start_pos_row").fetchall()
    finally:
        con.close()
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("module", help="the module's path, e.g. rig/loop/safety.py")
    ap.add_argument("--tests", help="pytest arguments (default: the module's test files)")
    ap.add_argument("--out", default=str(ROOT / "mutation"), help="folder for the report")
    ap.add_argument("--recheck", metavar="REPORT",
                    help="a report of an earlier run (OUT/<module>.json): run its surviving "
                         "mutants again against the tests as they are now, and report the "
                         "module's score with those the new tests kill")
    args = ap.parse_args(argv)
    module = args.module
    if not (ROOT / module).is_file():
        print(f"rig: {module}: no such module in the project", file=sys.stderr)
        return 2
    earlier = None
    if args.recheck is not None:
        try:
            earlier = json.loads(Path(args.recheck).read_text())
            if earlier["module"] != module:
                raise ValueError(f"it is a report of {earlier['module']}")
            if not all(isinstance(m["diff"], str) for m in earlier["survivors"]):
                raise ValueError("a survivor has no diff")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            print(f"rig: {args.recheck}: not a mutation report of {module}: {exc}",
                  file=sys.stderr)
            return 2
    tests = args.tests or MODULE_TESTS.get(module)
    if not tests:
        print(f"rig: {module}: no tests known for it; say which with --tests", file=sys.stderr)
        return 2
    if shutil.which("cosmic-ray", path=str(Path(sys.executable).parent)) is None:
        print("rig: cosmic-ray is not installed: pip install cosmic-ray", file=sys.stderr)
        return 2
    bindir = Path(sys.executable).parent
    sys.path.insert(0, str(ROOT))
    from rig.kernels import kernel_sources
    kernel_source = (ROOT / module).resolve() in {Path(p).resolve() for p in kernel_sources()}
    # a kernel source runs as plain Python (NUMBA_DISABLE_JIT: the mutated source itself,
    # with no compilation per mutant; numba's and Python's arithmetic agree on what these
    # kernels do, float64 throughout); any other module keeps the compiled library, built
    # once in the copy by the first run
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1",
               RIG_KERNELS="jit" if kernel_source else "compiled")
    if kernel_source:
        env["NUMBA_DISABLE_JIT"] = "1"
    with tempfile.TemporaryDirectory(prefix="rig-mutate-") as tmp:
        work = Path(tmp) / "project"
        project_copy(work)
        env["PYTHONPATH"] = str(work)
        env["RIG_KERNEL_DIR"] = str(Path(tmp) / "kernels")
        # the unmutated run: it must pass; then once more, warm (kernels built, files
        # cached), and that run's time sets the mutants' timeout: a cold first run took up
        # to 75 s, and five times it let a hanging mutant cost six minutes
        import time
        for _ in range(2):
            t0 = time.monotonic()
            base = subprocess.run(f"{sys.executable} -m pytest {PYTEST_ARGS} {tests}",
                                  shell=True, cwd=work, env=env, capture_output=True,
                                  text=True)
            if base.returncode != 0:
                print(f"rig: {module}: the tests fail before any mutation:\n"
                      f"{base.stdout[-2000:]}", file=sys.stderr)
                return 2
        timeout = max(30.0, 5 * (time.monotonic() - t0))
        if earlier is not None:
            return recheck(earlier, module, tests, work, env, timeout, Path(args.out))
        cfg = work / "mutate.toml"
        cfg.write_text(config_text(module, tests, timeout))
        db = work / "session.sqlite"
        subprocess.run([bindir / "cosmic-ray", "init", cfg, db], cwd=work, env=env, check=True)
        subprocess.run([bindir / "cr-filter-operators", db, cfg], cwd=work, env=env,
                       check=True, capture_output=True)
        pending = sum(1 for r in results(db) if r[3] is None)
        print(f"{module}: {pending} mutants against {tests} (about {timeout / 5:.0f} s each)",
              file=sys.stderr)
        proc = subprocess.Popen([bindir / "cosmic-ray", "exec", cfg, db], cwd=work, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        while proc.poll() is None:                    # progress from the session database
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                done = sum(1 for r in results(db) if r[3] not in (None, "SKIPPED"))
                print(f"  {done}/{pending} mutants run", file=sys.stderr)
        rows = results(db)
    ran = [r for r in rows if r[4] is not None]
    killed = [r for r in ran if r[4] in ("KILLED", "INCOMPETENT")]
    survived = [r for r in ran if r[4] == "SURVIVED"]
    return write_report(Path(args.out), module, tests, len(ran), len(killed),
                        [{"operator": r[1], "line": r[2], "diff": r[5]} for r in survived])


def apply_diff(work, diff, reverse=False):
    """Apply (or undo) one mutant's diff in the project copy. cosmic-ray's diffs are one hunk:
    its old block (context and removed lines) is replaced by its new block (context and
    added lines) where the old block stands nearest the hunk's line; its context may name
    blank lines past the end of the file (which `git apply` and `patch` refuse), so
    trailing blank context is dropped when the block is not found with it."""
    lines = diff.splitlines()
    path = next(ln[6:] for ln in lines if ln.startswith("+++ b/"))
    head = next(i for i, ln in enumerate(lines) if ln.startswith("@@"))
    at = int(lines[head].split()[1].split(",")[0].lstrip("-"))
    old, new = [], []
    for ln in lines[head + 1:]:
        tag, text = (ln[:1], ln[1:]) if ln else (" ", "")
        if tag in (" ", "-"):
            old.append(text)
        if tag in (" ", "+"):
            new.append(text)
    if reverse:
        old, new = new, old
    target = Path(work) / path
    text = target.read_text().split("\n")
    while True:
        n = len(old)
        starts = [i for i in range(len(text) - n + 1) if text[i:i + n] == old]
        if starts or not (old and new and old[-1] == "" and new[-1] == ""):
            break
        old, new = old[:-1], new[:-1]
    if not starts:
        raise ValueError(f"the mutant's lines are not in {path} near line {at}")
    i = min(starts, key=lambda j: abs(j + 1 - at))
    text[i:i + n] = new
    target.write_text("\n".join(text))


def recheck(earlier, module, tests, work, env, timeout, out):
    """The earlier run's survivors, each applied in turn and the tests run against it: a
    mutant the old tests killed stays killed (tests are only ever added), so the new score
    is the old kills plus the survivors killed now."""
    survivors = earlier["survivors"]
    print(f"{module}: {len(survivors)} survivors of {earlier['mutants']} mutants against "
          f"{tests}", file=sys.stderr)
    still = []
    for i, m in enumerate(survivors, 1):
        try:
            apply_diff(work, m["diff"])
        except ValueError as exc:
            # the code it mutated has changed since: it stays a survivor, marked, for a
            # full run (or a reading of the new code) to settle
            print(f"  {i}/{len(survivors)}: not applied ({exc}); kept as a survivor",
                  file=sys.stderr)
            still.append(dict(m, not_applied=True))
            continue
        try:
            r = subprocess.run(f"{sys.executable} -m pytest {PYTEST_ARGS} {tests}", shell=True,
                               cwd=work, env=env, capture_output=True, timeout=timeout)
            killed = r.returncode != 0
        except subprocess.TimeoutExpired:
            killed = True                            # as cosmic-ray counts a timeout
        finally:
            apply_diff(work, m["diff"], reverse=True)
        if not killed:
            still.append(m)
        print(f"  {i}/{len(survivors)} rechecked, {i - len(still)} killed", file=sys.stderr)
    return write_report(out, module, tests, earlier["mutants"],
                        earlier["killed"] + len(survivors) - len(still), still,
                        before={"killed": earlier["killed"], "mutants": earlier["mutants"]})


def write_report(out, module, tests, mutants, killed, survivors, before=None):
    """OUT/<module>.json (strict JSON) and .txt; the score line on stdout."""
    score = killed / mutants if mutants else float("nan")
    out.mkdir(parents=True, exist_ok=True)
    stem = module.replace("/", ".")
    report = {"module": module, "tests": tests, "mutants": mutants, "killed": killed,
              "survived": len(survivors), "score": round(score, 4), "survivors": survivors}
    if before is not None:
        report["before"] = before
    tmp_json = out / f".{stem}.json.partial"
    tmp_json.write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    os.replace(tmp_json, out / f"{stem}.json")
    text = [f"{module}: {killed} of {mutants} mutants killed ({100 * score:.1f} %)"
            + (f"; before {before['killed']} of {before['mutants']}" if before else "")]
    gone = " (not applied: its code has changed)"
    text += [f"\n--- survived{gone if m.get('not_applied') else ''}: {m['operator']} at line "
             f"{m['line']}\n{m['diff']}" for m in survivors]
    tmp_txt = out / f".{stem}.txt.partial"
    tmp_txt.write_text("\n".join(text) + "\n")
    os.replace(tmp_txt, out / f"{stem}.txt")
    print(text[0])
    for m in survivors:
        print(f"  survived: {m['operator']} at line {m['line']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
