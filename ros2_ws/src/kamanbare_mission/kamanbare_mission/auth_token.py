"""The Communication server's shared token: where it comes from, checked before it is trusted.

Order: the ``token_file`` parameter, else the environment variable named by ``token_env``, else a
fresh random token for this run, written (mode 0600, atomically) to
:func:`default_token_path` ``(port)`` once the server has bound its port, and removed at shutdown.

A token file is refused (:class:`TokenError`, a one-line reason) when it is not a regular file,
is owned by another user, is writable by group or others, is larger than MAX_TOKEN_FILE_BYTES or
holds no token. The default directory is the user's own (``$XDG_RUNTIME_DIR/kamanbare``, else
``$XDG_STATE_HOME/kamanbare`` or ``~/.local/state/kamanbare``), mode 0700, never a shared /tmp
path; a directory there owned by someone else is refused. Nothing here ever logs the token.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import secrets
import stat

MAX_TOKEN_FILE_BYTES = 4096
MIN_TOKEN_CHARS = 8


class TokenError(ValueError):
    """A token source that must not be trusted, or cannot be used."""


def _owner_mode_problem(st, what: str) -> str | None:
    uid = os.geteuid()
    if st.st_uid != uid:
        return f'{what} is owned by uid {st.st_uid}, not by this user (uid {uid})'
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f'{what} is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o}): chmod go-w it'
    return None


def read_token_file(path: str | os.PathLike) -> str:
    """The token in ``path``, after checking the file's type, owner and mode."""
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0))
    except OSError as e:
        raise TokenError(f'token file {path}: {e.strerror}') from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise TokenError(f'token file {path}: not a regular file')
    with os.fdopen(fd, 'rb') as fh:
        problem = _owner_mode_problem(st, f'token file {path}')
        if problem:
            raise TokenError(problem + '; refused')
        data = fh.read(MAX_TOKEN_FILE_BYTES + 1)
    if len(data) > MAX_TOKEN_FILE_BYTES:
        raise TokenError(f'token file {path}: larger than {MAX_TOKEN_FILE_BYTES} bytes')
    try:
        token = data.decode('utf-8').strip()
    except UnicodeDecodeError:
        raise TokenError(f'token file {path}: not UTF-8 text') from None
    if len(token) < MIN_TOKEN_CHARS:
        raise TokenError(f'token file {path}: the token must have at least {MIN_TOKEN_CHARS} characters')
    return token


def default_token_dir() -> pathlib.Path:
    runtime = os.environ.get('XDG_RUNTIME_DIR')
    if runtime and os.path.isabs(runtime):
        return pathlib.Path(runtime) / 'kamanbare'
    state = os.environ.get('XDG_STATE_HOME')
    base = pathlib.Path(state) if state and os.path.isabs(state) else pathlib.Path.home() / '.local' / 'state'
    return base / 'kamanbare'


def default_token_path(port: int) -> pathlib.Path:
    """Where this run's generated token goes: one file per server port (each start writes a new token)."""
    return default_token_dir() / f'token-{int(port)}'


def private_dir(path: pathlib.Path) -> pathlib.Path:
    """Create ``path`` (mode 0700) or check that it is this user's own directory, not a symlink."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        path.mkdir(mode=0o700)
    except FileExistsError:
        pass
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise TokenError(f'token directory {path}: not a directory (a symlink?); refused')
    problem = _owner_mode_problem(st, f'token directory {path}')
    if problem:
        raise TokenError(problem + '; refused')
    if stat.S_IMODE(st.st_mode) & 0o077:
        os.chmod(path, 0o700)
    return path


def write_token(path: pathlib.Path, token: str) -> pathlib.Path:
    """Write ``token`` to ``path`` (mode 0600) atomically, in a private directory."""
    private_dir(path.parent)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | getattr(os, 'O_CLOEXEC', 0), 0o600)
    try:
        with os.fdopen(fd, 'w') as fh:
            fh.write(token + '\n')
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def new_token() -> str:
    return secrets.token_urlsafe(24)


def load_token(token_file: str, token_env: str, log) -> str | None:
    """The configured token (file, then environment), or None: the caller generates one for the run."""
    if token_file:
        token = read_token_file(token_file)
        log.info(f'token read from {token_file}')
        return token
    value = os.environ.get(token_env, '').strip() if token_env else ''
    if value:
        if len(value) < MIN_TOKEN_CHARS:
            raise TokenError(f'${token_env}: the token must have at least {MIN_TOKEN_CHARS} characters')
        log.info(f'token read from ${token_env}')
        return value
    return None
