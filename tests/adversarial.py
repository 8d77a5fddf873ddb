"""Helpers of the adversarial suite: run the CLI in-process against hostile input and check
the promise: exit 2, one stderr line `rig: SOURCE: problem`, no traceback, and every file
that existed before unchanged. Each case is counted for the suite's closing figure."""
import hashlib
import os
from pathlib import Path

from rig.cli import main

TRIED = {"cases": 0, "refused_cleanly": 0, "accepted": 0}


def snapshot(*paths):
    """{path: (size, mtime_ns, sha256)} of the files that exist among paths."""
    out = {}
    for p in paths:
        p = Path(p)
        if p.is_file():
            st = p.stat()
            out[p] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, argv, *needles, keep=(), source=None):
    """Run argv; assert a clean refusal naming `source` (if given) and containing needles;
    files in `keep` unchanged. Returns the stderr line."""
    before = snapshot(*keep)
    code, out, err = run(capsys, *argv)
    TRIED["cases"] += 1
    lines = err.strip().splitlines()
    assert code == 2, (argv, code, err)
    assert len(lines) == 1, (argv, err)
    line = lines[0]
    assert line.startswith("rig: ") and "Traceback" not in err, line
    if source is not None:
        assert line.startswith(f"rig: {source}"), (source, line)
    for n in needles:
        assert n in line, (n, line)
    assert snapshot(*keep) == before, f"a file changed: {argv}"
    TRIED["refused_cleanly"] += 1
    return line


def refused_or_accepted(capsys, argv, keep=()):
    """For generated input that may be harmless: either a clean run (exit 0) or a clean
    refusal; never a traceback, never another exit status. Files in `keep` unchanged on a
    refusal. Returns (exit status, stdout)."""
    before = snapshot(*keep)
    code, out, err = run(capsys, *argv)
    TRIED["cases"] += 1
    assert "Traceback" not in err, err
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        lines = [ln for ln in err.strip().splitlines() if "warning:" not in ln]
        assert len(lines) == 1 and lines[0].startswith("rig: "), err
        assert snapshot(*keep) == before, f"a file changed: {argv}"
        TRIED["refused_cleanly"] += 1
    else:
        TRIED["accepted"] += 1
        for ln in err.strip().splitlines():
            assert ln.startswith("rig: ") and "warning:" in ln, err
    return code, out


def existing_file(path, content=b"precious results of an earlier run\n"):
    path = Path(path)
    path.write_bytes(content)
    os.utime(path, ns=(1_000_000_000, 1_000_000_000))
    return path
