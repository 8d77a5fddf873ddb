"""Who may use a station: its users file (argon2id hashes, a role each), the login check and
its rate limit.

    [users.ana]
    role = "operator"                 # viewer | operator | engineer
    password = "$argon2id$v=19$m=65536,t=3,p=4$..."

`rig station user add FILE NAME --role ROLE` writes an entry (the password read twice at
the terminal, or one line of standard input), the file replaced whole or not at all, mode
0600. Roles, each with the rights of those before it:

- viewer: every page; disable (a request that makes the rig safer is never refused for
  who asks, as the daemon's own rule);
- operator: enable, reset, run a plan of the station, answer its prompts, abort it;
- engineer: a dry run of a bench's plan on the simulated plant.
"""
import math
import os
import re
import time
from dataclasses import dataclass
from typing import Literal

from pydantic import Field

from rig.config.schema import Strict
from rig.errors import RigInputError
from rig.station import ROLES

NAME = r"^[a-z_][a-z0-9_.-]{0,31}$"      # a login name, as useradd takes one
PASSWORD_MIN = 8
PASSWORD_MAX = 1024


def may(role, right):
    """Whether a role has a right: view, disable (viewer); enable, reset, run (operator);
    dry_run (engineer)."""
    need = {"view": "viewer", "disable": "viewer", "enable": "operator", "reset": "operator",
            "run": "operator", "dry_run": "engineer"}[right]
    return ROLES.index(role) >= ROLES.index(need)


class UserEntry(Strict):
    role: Literal["viewer", "operator", "engineer"]
    password: str | None = Field(None, pattern=r"^\$argon2id\$", max_length=256)


class UsersFile(Strict):
    users: dict[str, UserEntry] = Field(default_factory=dict, max_length=10000)


def _hasher():
    from argon2 import PasswordHasher
    return PasswordHasher()          # argon2id, RFC 9106's low-memory profile


def read_users(path):
    """{name: UserEntry} of a users file, validated: names as login names, each a role and
    an argon2id hash (or none: logged in only by the lab's proxy)."""
    from rig.config.files import read_toml, validate
    doc = read_toml(path)
    f = validate(UsersFile, doc, path, {})
    for name in f.users:
        if not re.fullmatch(NAME, name):
            raise RigInputError(path, f"users.{name}: a login name is 1 to 32 characters: "
                                      f"a-z 0-9 _ . -, starting with a letter or _")
    return dict(f.users)


def add_user(path, name, role, password):
    """Add or replace a user's entry; the file is written whole under a temporary name,
    mode 0600, and renamed over the old one."""
    if not re.fullmatch(NAME, name):
        raise RigInputError("NAME", f"{name!r}: a login name is 1 to 32 characters: a-z 0-9 "
                                    f"_ . -, starting with a letter or _")
    if role not in ROLES:
        raise RigInputError("--role", f"{role!r}: one of {', '.join(ROLES)}")
    check_password(password)
    users = read_users(path) if os.path.exists(path) else {}
    users[name] = UserEntry(role=role, password=_hasher().hash(password))
    _write_users(path, users)


def remove_user(path, name):
    """Remove a user's entry (their sessions end at their next request); the file written
    whole, as add_user writes it."""
    users = read_users(path)
    if name not in users:
        raise RigInputError(path, f"no user {name!r}")
    del users[name]
    _write_users(path, users)


def _write_users(path, users):
    import tomli_w

    from rig.outputs import OutputFile
    doc = {"users": {n: {k: v for k, v in u.model_dump().items() if v is not None}
                     for n, u in sorted(users.items())}}
    with OutputFile(path, "USERS") as out:
        fd = os.open(out.temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(b"# the station's users: rig station user add FILE NAME --role ROLE\n")
            tomli_w.dump(doc, fh)
        out.commit()


def check_password(password):
    if not isinstance(password, str) or not PASSWORD_MIN <= len(password) <= PASSWORD_MAX:
        raise RigInputError("password", f"{PASSWORD_MIN} to {PASSWORD_MAX} characters")
    if not password.isprintable():
        raise RigInputError("password", "printable characters only")


@dataclass
class _Failures:
    count: int = 0
    locked_until: float = -math.inf


class LoginLimiter:
    """Wrong passwords slow the next try: after FREE failures in a row for one name each
    further failure locks that name for a time that doubles, from FIRST_LOCK_S up to
    MAX_LOCK_S; a good login clears its name. One address is locked so only after
    ADDRESS_FREE failures in a row (a bench PC's every login comes from 127.0.0.1: one
    operator's typos must not lock out the next). While locked a login is refused without
    its password being checked. clock: seconds of a monotonic clock (a test injects its
    own)."""
    FREE = 5
    ADDRESS_FREE = 20
    FIRST_LOCK_S = 30.0
    MAX_LOCK_S = 900.0

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self._by = {}

    def _free(self, key):
        return self.ADDRESS_FREE if key.startswith("address:") else self.FREE

    def locked_for(self, *keys):
        """Seconds until every key may try again (0: now)."""
        now = self.clock()
        return max([0.0] + [self._by[k].locked_until - now for k in keys if k in self._by])

    def failed(self, *keys):
        now = self.clock()
        for k in keys:
            f = self._by.setdefault(k, _Failures())
            f.count += 1
            free = self._free(k)
            if f.count >= free:
                lock = min(self.MAX_LOCK_S, self.FIRST_LOCK_S * 2 ** (f.count - free))
                f.locked_until = now + lock
        if len(self._by) > 100_000:          # a flood of names: forget the unlocked ones
            self._by = {k: f for k, f in self._by.items() if f.locked_until > now}

    def succeeded(self, key):
        self._by.pop(key, None)


class Users:
    """The station's users (reloaded when the file changes) and the login check."""

    def __init__(self, path, clock=time.monotonic):
        self.path = path
        self.limiter = LoginLimiter(clock)
        self._stamp = None
        self._users = {}
        self._dummy = None
        self.reload()

    def reload(self):
        if self.path is None:
            return
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            raise RigInputError(self.path, "no users file (rig station user add "
                                           f"{self.path} NAME --role ROLE)") from None
        stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
        if stamp != self._stamp:
            self._users = read_users(self.path)
            self._stamp = stamp

    def role(self, name):
        """The role of a user the station knows, or None; the file is read again when it
        has changed (a removed user is nobody from their next request), and a file that
        no longer reads knows nobody until it is mended."""
        try:
            self.reload()
        except RigInputError:
            return None
        u = self._users.get(name)
        return u.role if u is not None else None

    def login(self, name, password, address):
        """(role, None) for a good name and password; (None, why) otherwise, why one of
        "locked" (with the seconds left as its third item), "wrong". The same answer and
        about the same time for an unknown name as for a wrong password."""
        from argon2.exceptions import InvalidHashError, VerificationError
        keys = (f"user:{name}", f"address:{address}")
        left = self.limiter.locked_for(*keys)
        if left > 0:
            return None, "locked", left
        try:
            self.reload()
        except RigInputError:
            return None, "wrong", 0.0
        u = self._users.get(name) if isinstance(name, str) else None
        ok = False
        if u is not None and u.password is not None and isinstance(password, str):
            try:
                ok = _hasher().verify(u.password, password)
            except (VerificationError, InvalidHashError):
                ok = False
        else:
            # the work of a verification all the same: an unknown name is not told apart
            # by the time its answer takes
            if self._dummy is None:
                self._dummy = _hasher().hash("not a password of anyone's")
            try:
                _hasher().verify(self._dummy, "wrong")
            except VerificationError:
                pass
        if not ok:
            self.limiter.failed(*keys)
            return None, "wrong", 0.0
        self.limiter.succeeded(f"user:{name}")
        self.limiter.succeeded(f"address:{address}")
        return u.role, None, 0.0
