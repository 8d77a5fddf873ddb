"""What every compiled kernel shares (the articles' plants and controllers, and the shared
laws beside them): how it is compiled and loaded, the substeps of a control period, and the
parameter array a plant kernel reads by named index.

Kernels are written once, in numba's subset of Python, and decorated with `compiled`.
A kernel that Python calls names its numba signature (`@compiled("void(f8[:], ...)")`);
the helpers that only kernels call name none. They run in one of two ways, the same source
either way:

- `RIG_KERNELS=compiled` (the default): every kernel of both packages is compiled ahead
  of time, once, into one extension module by numba's `pycc` (generic x86-64/aarch64 code,
  so that a library built on one machine runs on any of its kind). A process then loads it
  in about a millisecond and never imports numba: that is two thirds of a second of every
  replay's start-up (numba's import and its cache loading). The library's name carries a
  hash of the kernel sources, NumPy's version and the interpreter: an edited kernel is
  rebuilt (about ten seconds, with a line on stderr) the first time it is used, under a
  lock so that parallel processes (Dask workers, several replays) build it once.
  `python -m rig.kernels build` builds it ahead (the Makefile does). If it cannot
  be built (no C compiler, an unwritable directory), one line on stderr says why and the
  kernels run under numba's JIT as below. In a process that uses the library, a helper
  with no signature is its plain Python function (tests and tools may call it).
- `RIG_KERNELS=jit`: numba's JIT with its cache (`@njit(cache=True)`), for work on the
  kernels themselves. tests/test_kernels.py checks that both give the same log.

The library lives in the user's cache, `$XDG_CACHE_HOME/ehps-rig/kernels/` (by default
`~/.cache/ehps-rig/kernels/`; `RIG_KERNEL_DIR` elsewhere), never beside the installed
sources: an installed package's folder is not the user's to write. One cache serves every
checkout, venv and install of the user's: the name's hash tells their libraries apart, and a
build keeps the KEPT_LIBRARIES newest, so that two checkouts do not rebuild each other's
away. Which modules hold kernels is found in the article packages
(rig.config.articles.KERNEL_PACKAGES), as the rig finds the articles themselves.
"""
import enum
import fcntl
import hashlib
import importlib.util
import os
import platform
import subprocess
import sys
import sysconfig
from pathlib import Path
from typing import Any

import numpy as np

MODE_ENV = "RIG_KERNELS"
DIR_ENV = "RIG_KERNEL_DIR"
MODES = ("compiled", "jit")
_DECORATOR = "@compiled"
LIBRARY_PREFIX = "_rig_kernels_"

# (export name, function, signature) of every signed kernel (jit mode)
_EXPORTS: list[tuple[str, Any, str]] = []
_state = {"mode": None, "library": None}


def _package_roots():
    """{folder: dotted package name} of the packages whose modules may hold kernels: every
    folder on each kernel package's __path__ (an article of a lab's own project folder
    extends it, rig.config.articles)."""
    from rig.config.articles import KERNEL_PACKAGES
    roots = {}
    for name in KERNEL_PACKAGES:
        for folder in importlib.import_module(name).__path__:
            roots.setdefault(Path(folder).resolve(), name)
    return roots


def kernel_sources(*folders):
    """The modules that define compiled kernels (their text names the decorator), in the
    given folders (default: those of the kernel packages)."""
    folders = folders or tuple(_package_roots())
    return [p for folder in folders for p in sorted(Path(folder).rglob("*.py"))
            if "__pycache__" not in p.parts and _DECORATOR in p.read_text(encoding="utf-8")]


def module_name(path, roots=None):
    """The dotted module name of a kernel source (plant_models/ARTICLE/MODULE.py:
    rig_plant_models.ARTICLE.MODULE); ValueError outside the kernel packages."""
    path = Path(path).resolve()
    for folder, package in (roots or _package_roots()).items():
        if path.is_relative_to(folder):
            rel = path.relative_to(folder).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            return ".".join((package,) + parts)
    raise ValueError(f"{path} is in none of the kernel packages")


def library_key(sources):
    """Hash of what the compiled library depends on: the kernel sources, NumPy (its C API),
    the interpreter and the machine."""
    h = hashlib.sha256()
    roots = _package_roots()            # once: each source is placed among the same roots
    for p in sources:
        try:
            name = module_name(p, roots)
        except ValueError:             # a source outside the project (a test's own)
            name = Path(p).name
        h.update(name.encode() + b"\0" + Path(p).read_bytes() + b"\0")
    h.update(f"{np.__version__}\0{sys.version}\0{platform.machine()}".encode())
    return h.hexdigest()[:20]


def user_cache():
    """The rig's folder of the user's cache: $XDG_CACHE_HOME/ehps-rig (~/.cache/ehps-rig)."""
    cache = os.environ.get("XDG_CACHE_HOME") or ""
    base = Path(cache) if Path(cache).is_absolute() else Path.home() / ".cache"
    return base / "ehps-rig"


def kernel_dir():
    """Where the library is kept: RIG_KERNEL_DIR, else the user's cache (XDG)."""
    if os.environ.get(DIR_ENV):
        return Path(os.environ[DIR_ENV])
    return user_cache() / "kernels"


def numba_cache_dir(sources=None):
    """Where numba's JIT keeps what it compiled (NUMBA_CACHE_DIR, unless set): the user's
    cache, never __pycache__ beside the sources, which an installed package's are not the
    user's to write (and which would outlive an uninstall); a folder per library_key of
    the kernel sources. numba checks a cached kernel against its own file only, so a
    kernel that inlines a helper from another module (every plant's, the shared laws of
    rig_plant_models.hydraulics) would otherwise keep running the helper's old code after
    the helper changed."""
    if sources is not None:
        return user_cache() / "numba" / library_key(sources)
    if _state.get("numba_key") is None:          # the sources' hash, once a process
        _state["numba_key"] = library_key(kernel_sources())
        _prune_jit_caches(user_cache() / "numba", _state["numba_key"])
    return user_cache() / "numba" / _state["numba_key"]


def _prune_jit_caches(root, key):
    """Where the JIT's cache of `key` is new: remove all but the KEPT_LIBRARIES most
    recently used caches beside it (as prune_libraries does for the libraries), and what the
    flat cache of before the per-key folders left there. A process still using a removed
    cache only compiles again."""
    import shutil
    root = Path(root)
    if (root / key).is_dir() or not root.is_dir():
        return
    keyed = sorted((p for p in root.iterdir() if p.is_dir() and len(p.name) == 20
                    and all(c in "0123456789abcdef" for c in p.name)),
                   key=lambda p: p.stat().st_mtime, reverse=True)
    old = keyed[KEPT_LIBRARIES - 1:] + [p for p in root.iterdir() if p not in keyed]
    for p in old:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def library_path(directory=None, sources=None):
    name = LIBRARY_PREFIX + library_key(kernel_sources() if sources is None else sources)
    return (directory or kernel_dir()) / (name + sysconfig.get_config_var("EXT_SUFFIX")), name


def _load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _one_line(text):
    """A stderr line whatever a path in it holds (RIG_KERNEL_DIR with a newline)."""
    from rig.errors import one_line
    return one_line(text)


def _library():
    """The compiled library, built first if it is missing; None in jit mode or when it
    cannot be built (then said once on stderr)."""
    if _state["mode"] is not None:
        return _state["library"]
    mode = os.environ.get(MODE_ENV, "compiled")
    if mode not in MODES:
        raise ValueError(f"{MODE_ENV}={mode!r}: expected one of {', '.join(MODES)}")
    library = None
    if mode == "compiled":
        path, name = library_path()
        try:
            if not path.is_file():
                _build_locked(path)
            if not path.is_file():
                raise OSError(f"the build made no {path.name}: its kernel sources were not "
                              f"this process's")
            library = _load(path, name)
        except (OSError, ImportError, subprocess.CalledProcessError) as exc:
            why = getattr(exc, "stderr", None) or str(exc)
            why = why.strip().splitlines()[-1] if why.strip() else type(exc).__name__
            print(_one_line(f"rig: compiled kernels: cannot build their library in "
                            f"{path.parent} ({why}); running them under numba's JIT"),
                  file=sys.stderr)
            mode = "jit"
    _state["mode"], _state["library"] = mode, library
    return library


def kernel_mode():
    """'compiled' or 'jit': how this process runs the kernels."""
    _library()
    return _state["mode"]


def _build_locked(path):
    """Build the library into path's directory, once across processes (a file lock); the
    build runs in a child process with RIG_KERNELS=jit, which imports the kernel modules
    under numba."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.parent / ".rig_kernels.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file():
            return             # built by another process while this one waited
        print(_one_line(f"rig: compiled kernels: building their library in {path.parent} "
                        f"(once per change of a kernel, about ten seconds)"), file=sys.stderr)
        from rig.config.articles import PROJECTS_ENV, added_projects
        # the build sees the same kernel sources as this process: its project folders too
        env = dict(os.environ, **{MODE_ENV: "jit",
                                  PROJECTS_ENV: os.pathsep.join(map(str, added_projects()))})
        subprocess.run([sys.executable, "-m", "rig.kernels", "build", "--dir",
                        str(path.parent)], env=env, check=True, capture_output=True,
                       text=True)


def compiled(signature=None):
    """Decorator of a kernel or helper (see the module's docstring). signature: the
    numba signature of a kernel that Python calls; None for a helper only kernels call."""
    if callable(signature):            # bare @compiled
        return compiled()(signature)

    def decorate(func):
        library = _library()
        export = f"{func.__module__.replace('.', '_')}__{func.__name__}"
        if library is not None:
            return getattr(library, export) if signature else func
        os.environ.setdefault("NUMBA_CACHE_DIR", str(numba_cache_dir()))
        from numba import njit
        jitted = njit(cache=True)(func)
        if signature:
            _EXPORTS.append((export, jitted, signature))
        return jitted
    return decorate


def build(directory):
    """Compile every signed kernel of the kernel packages into the library in `directory`;
    returns its path. Runs in jit mode (the kernels must be numba dispatchers to be compiled)."""
    import importlib
    import tempfile
    import warnings
    if os.environ.get(MODE_ENV) != "jit":
        raise RuntimeError(f"build with {MODE_ENV}=jit")
    directory = Path(directory)
    sources = kernel_sources()
    roots = _package_roots()
    for p in sources:
        importlib.import_module(module_name(p, roots))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")      # pycc's pending deprecation
        from numba.pycc import CC
    path, name = library_path(directory, sources)
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.verbose = False
        for export, jitted, signature in _EXPORTS:
            cc.export(export, signature)(jitted.py_func)
        cc.compile()
        os.replace(Path(tmp) / path.name, path)        # complete, then in place
    prune_libraries(directory, keep=path)
    return path


KEPT_LIBRARIES = 8    # the cache serves several checkouts and venvs: each keeps its own


def prune_libraries(directory, keep=None):
    """Remove all but the KEPT_LIBRARIES most recently built libraries in directory (never
    `keep`): one user's checkouts, venvs and installs share the cache, each with the
    library of its own sources, and none may remove another's that is still in use."""
    libraries = sorted(Path(directory).glob(LIBRARY_PREFIX + "*"),
                       key=lambda p: p.stat().st_mtime, reverse=True)
    for old in [p for p in libraries if p != keep][KEPT_LIBRARIES - 1:]:
        old.unlink(missing_ok=True)


def substeps_per_period(period_s, substep_s):
    """The whole number of plant substeps in a control period, or ValueError."""
    n_sub = period_s / substep_s
    if abs(n_sub - round(n_sub)) > 1e-9 or round(n_sub) < 1:
        raise ValueError(f"control period {period_s} s is not a whole number of plant "
                         f"substeps ({substep_s} s)")
    return int(round(n_sub))


class Layout(enum.IntEnum):
    """The layout of a kernel's state, parameter or output array: one member per slot, in
    the array's order, each declared by name where a grep finds it (`J_SPOOL = auto()`),
    numbered from 0 (or from an explicit first value, for a layout that continues
    another's). Numba compiles a member as the integer constant it is (`p[Param.J_SPOOL]`).

        class Param(Layout):
            J_SPOOL = auto()
            J_SLEEVE = auto()

    `Param.names()` gives the slots' names in lower case (the keys of the parameter values);
    `len(Param)` the array's length (for a layout that starts at 0)."""

    @staticmethod
    def _generate_next_value_(name, start, count, last_values):
        return last_values[-1] + 1 if last_values else 0

    @classmethod
    def names(cls):
        return tuple(m.name.lower() for m in cls)

    @classmethod
    def end(cls):
        """One past the last slot: where a layout that continues this one starts."""
        return max(cls) + 1


def ledger_values(state, layout):
    """{slot name in lower case: value} of a state array's slots of `layout` (a plant's oil
    ledger, m^3), as plain floats."""
    return {m.name.lower(): float(state[m]) for m in layout}


LEDGER_KINDS = ("stored", "unstored", "cavitated")     # hydraulics.kept_volume_step's slots


def ledger_volumes(ledger):
    """(ports, volumes) of a plant's oil ledger (ledger_values of its layout): {port: m^3}
    of the oil_ slots, and {volume: {stored, unstored, cavitated} m^3} of the volumes kept
    by kept_volume_step (named stored_<volume>, unstored_<volume>, cavitated_<volume>)."""
    ports = {k: v for k, v in ledger.items() if k.startswith("oil_")}
    volumes = {k[len("stored_"):]: {kind: ledger[f"{kind}_{k[len('stored_'):]}"]
                                    for kind in LEDGER_KINDS}
               for k in ledger if k.startswith("stored_")}
    return ports, volumes


def parameter_array(names, values, what):
    """values ({name: SI value}) as a float array in the kernel's order `names`."""
    missing = [n for n in names if n not in values]
    if missing:
        raise ValueError(f"{what} parameters missing: {missing}")
    return np.array([float(values[n]) for n in names])


def load_kernel(advance, state, *args):
    """Call a compiled kernel once for one substep on scratch copies of its state and
    outputs, so that loading it (a third of a second from numba's cache) happens when the
    plant is built, not in the first period of a run on a real clock. args: the kernel's
    arguments after the state, the outputs array last; the substep count is passed as 1
    where the kernel's argument list has `n_sub` (the second to last)."""
    scratch = [a.copy() if hasattr(a, "copy") else a for a in args]
    scratch[-2] = 1
    advance(state.copy(), *scratch)


def split_step(step, commands, split, n_substeps):
    """A single-command plant's period: step(command, n=None) over the whole period, or with
    split = (earlier commands, n) its first n substeps under the earlier command (the bench's
    transport delay, rig.sim.plant_node) and the rest under the present one."""
    if split is not None and split[1] > 0:
        step(split[0][0], split[1])
        return step(commands[0], n_substeps - split[1])
    return step(commands[0])


def main(argv=None):
    import argparse
    ap = argparse.ArgumentParser(prog="python -m rig.kernels",
                                 description="Compile the plant and controller kernels ahead of time.")
    ap.add_argument("command", choices=["build"])
    ap.add_argument("--dir", type=Path, default=None, help="where (default: RIG_KERNEL_DIR "
                    "or ~/.cache/ehps-rig/kernels)")
    args = ap.parse_args(argv)
    directory = args.dir or kernel_dir()
    if os.environ.get(MODE_ENV) != "jit":       # the build itself runs under the JIT
        env = dict(os.environ, **{MODE_ENV: "jit"})
        return subprocess.run([sys.executable, "-m", "rig.kernels", "build", "--dir",
                               str(directory)], env=env).returncode
    from rig import kernels  # the module the kernels registered with (not __main__)
    from rig.config.articles import PROJECTS_ENV, add_project
    for root in os.environ.get(PROJECTS_ENV, "").split(os.pathsep):
        if root:
            add_project(root)
    print(kernels.build(directory))
    return 0


if __name__ == "__main__":
    sys.exit(main())
