"""Output files: checked before any work starts, written under a temporary name beside the
final one, renamed only when complete, and locked while being written.

    with OutputFile(path, "--out") as out:     # checks the path, takes the lock
        write(out.temp)                        # <stem>.partial<suffix> in the same folder
        out.commit()                           # rename over the final name (atomic)

An existing file is therefore never replaced by a worse one: a run that fails leaves the
old file as it was, and what it had written stays readable under the temporary name (see
`abort`). A second process writing the same output is refused while the first holds the
lock (`.<name>.lock`, flock, removed when done).
"""
import contextlib
import errno
import fcntl
import os
import stat
import warnings
from pathlib import Path

from rig.errors import RigInputError


def partial_name(path):
    """NAME.partial.EXT beside the output; EXT in lower case, as some writers force it
    (asammdf writes UP.partial.mf4 when given UP.partial.MF4)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.partial{path.suffix.lower()}")


def check_output_path(path, source):
    """Refuse an output path that cannot become a regular file we may write. Returns the
    path. source: the option that named it ("--out", "-o")."""
    path = Path(path)
    if not str(path) or path.name in ("", ".", ".."):
        raise RigInputError(source, f"{str(path)!r} is not a file name")
    try:
        st = path.stat()
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise RigInputError(source, f"{path}: {exc.strerror}") from None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise RigInputError(source, f"{path} is a directory, not a file")
        if not stat.S_ISREG(st.st_mode):
            raise RigInputError(source, f"{path} exists and is not a regular file")
    parent = path.parent
    if not parent.exists():
        raise RigInputError(source, f"{path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise RigInputError(source, f"{path}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise RigInputError(source, f"{path}: folder {parent} is not writable")
    return path


class OutputFile:
    """One output being written; see the module docstring."""

    def __init__(self, path, source):
        self.path = check_output_path(path, source)
        self.source = source
        self.temp = partial_name(self.path)
        self.lock_path = self.path.with_name(f".{self.path.name}.lock")
        self._lock_fd = None
        self.committed = False
        self.aborted = False

    # -- the lock --------------------------------------------------------------------
    def acquire(self):
        for _ in range(3):
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise RigInputError(self.source, f"{self.path}: cannot write in its folder: "
                                                 f"{exc.strerror}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise RigInputError(self.source, f"{self.path} is being written by another "
                                                     f"process (lock {self.lock_path.name})") from None
                raise RigInputError(self.source, f"{self.path}: cannot lock: "
                                                 f"{exc.strerror}") from None
            try:   # the holder before us may have removed the lock file we opened
                same = os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._lock_fd = fd
                try:
                    self.temp.unlink()      # a stale partial of an earlier, killed run
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    self.release()
                    raise RigInputError(self.source, f"{self.temp}: {exc.strerror}") from None
                return self
            os.close(fd)
        raise RigInputError(self.source, f"{self.path}: lock {self.lock_path.name} keeps changing")

    def release(self):
        if self._lock_fd is not None:
            try:
                os.unlink(self.lock_path)
            except OSError:
                pass
            os.close(self._lock_fd)
            self._lock_fd = None

    # -- the outcome -----------------------------------------------------------------
    def commit(self):
        """The temporary file is complete: it takes the final name."""
        os.replace(self.temp, self.path)
        self.committed = True

    def abort(self, keep=True):
        """The output is not complete: the final name stays as it was. keep: leave what was
        written under the temporary name (returns that path, or None if nothing is there)."""
        self.aborted = True
        if not self.temp.exists():
            return None
        if keep and self.temp.stat().st_size > 0:
            return self.temp
        self.temp.unlink()
        return None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, exc_type, *_):
        try:
            if exc_type is not None and not (self.committed or self.aborted):
                self.abort(keep=False)
        finally:
            self.release()


def write_text_output(path, source, write):
    """Write a text output (CSV, JSON) completely or not at all: write(fh) fills it."""
    with OutputFile(path, source) as out:
        try:
            with open(out.temp, "x", newline="") as fh:
                write(fh)
        except OSError as exc:
            raise RigInputError(source, f"{path}: {exc.strerror or exc}") from None
        out.commit()


@contextlib.contextmanager
def quiet_glyphs():
    """matplotlib's warning for a character its fonts lack (CJK, a control character in a
    name the user gave): the figure shows a box, stderr stays the rig's."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Glyph \d+ .*missing from")
        warnings.filterwarnings("ignore", message=r"Matplotlib currently does not support")
        yield


def save_figure(fig, path, source, **kwargs):
    """matplotlib savefig through the temporary name (format from the final suffix)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    # pgf needs a TeX installation, which no bench PC is assumed to have
    supported = {k: v for k, v in fig.canvas.get_supported_filetypes().items() if k != "pgf"}
    if fmt not in supported:
        raise RigInputError(source, f"{path}: plot format {fmt!r} is not one of "
                                    f"{', '.join(sorted(supported))}")
    with OutputFile(path, source) as out:
        try:
            with quiet_glyphs():
                fig.savefig(out.temp, format=fmt, **kwargs)
        except OSError as exc:
            raise RigInputError(source, f"{path}: {exc.strerror or exc}") from None
        out.commit()


def progress_bar(desc, total, unit="cycle", iterable=None):
    """The rig's progress bar on a terminal (tqdm): what long work shows, gone when done."""
    from tqdm import tqdm
    return tqdm(iterable, total=total, unit=unit, desc=desc, leave=False, mininterval=0.5)


# characters XML 1.0 forbids (the C0 controls but tab, LF and CR; the surrogates; U+FFFE
# and U+FFFF), which no escaping can carry
_XML_FORBIDDEN = dict.fromkeys([*range(0x00, 0x09), 0x0B, 0x0C, *range(0x0E, 0x20),
                                *range(0xD800, 0xE000), 0xFFFE, 0xFFFF], "\ufffd")


def xml_text(text):
    """`text` with each character XML 1.0 cannot hold replaced by U+FFFD, so that an XML
    writer's escaping (of &, < and >) gives a well-formed document."""
    return str(text).translate(_XML_FORBIDDEN)
