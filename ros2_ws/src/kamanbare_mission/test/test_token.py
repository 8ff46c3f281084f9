"""Where Communication's shared token comes from, the checks on its file, and that it is never logged."""

import os
import stat

import pytest

from kamanbare_mission.auth_token import (
    MAX_TOKEN_FILE_BYTES,
    TokenError,
    default_token_dir,
    default_token_path,
    new_token,
    read_token_file,
    write_token,
)
from kamanbare_mission.communication_node import load_token


class Log:
    def __init__(self):
        self.lines = []

    def info(self, msg):
        self.lines.append(msg)


def test_file_then_env_then_none(tmp_path, monkeypatch):
    log = Log()
    f = tmp_path / 'tok'
    f.write_text('  from-file-token \n')
    os.chmod(f, 0o600)
    monkeypatch.setenv('KB_TEST_TOKEN', 'from-env-token')
    assert load_token(str(f), 'KB_TEST_TOKEN', log) == 'from-file-token'
    assert load_token('', 'KB_TEST_TOKEN', log) == 'from-env-token'
    monkeypatch.delenv('KB_TEST_TOKEN')
    assert load_token('', 'KB_TEST_TOKEN', log) is None        # the node makes a token for the run
    text = '\n'.join(log.lines)
    assert str(f) in text and '$KB_TEST_TOKEN' in text
    for secret in ('from-file-token', 'from-env-token'):
        assert secret not in text


def test_generated_token_per_run_in_a_private_directory(tmp_path, monkeypatch):
    monkeypatch.setenv('XDG_RUNTIME_DIR', str(tmp_path / 'run'))
    assert default_token_dir() == tmp_path / 'run' / 'kamanbare'
    first, second = new_token(), new_token()
    assert first != second and len(first) >= 24
    path = write_token(default_token_path(7800), first)
    assert path == tmp_path / 'run' / 'kamanbare' / 'token-7800'
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(path.parent).st_mode) == 0o700
    assert read_token_file(path) == first
    write_token(path, second)                                   # the next run replaces it atomically
    assert read_token_file(path) == second
    assert sorted(os.listdir(path.parent)) == ['token-7800']    # no temporary file left
    assert write_token(default_token_path(7801), first) != path  # two servers, two files
    # without XDG_RUNTIME_DIR: the user's state directory, never a shared /tmp path
    monkeypatch.delenv('XDG_RUNTIME_DIR')
    monkeypatch.setenv('XDG_STATE_HOME', str(tmp_path / 'state'))
    assert default_token_dir() == tmp_path / 'state' / 'kamanbare'
    monkeypatch.delenv('XDG_STATE_HOME')
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    assert not str(default_token_dir()).startswith('/tmp/kamanbare')
    assert str(default_token_dir()).startswith(str(tmp_path / 'home'))


def test_unsafe_token_files_refused_with_a_reason(tmp_path):
    bad = []
    f = tmp_path / 'tok'
    f.write_text('a-good-long-token\n')
    for mode in (0o666, 0o620, 0o602):
        os.chmod(f, mode)
        with pytest.raises(TokenError, match='writable by group or others'):
            read_token_file(f)
        bad.append(f'mode {mode:o}')
    os.chmod(f, 0o644)
    assert read_token_file(f) == 'a-good-long-token'            # readable by others is allowed
    other = tmp_path / 'other'
    other.write_text('a-good-long-token\n')
    if os.geteuid() == 0:
        os.chown(other, 65534, 65534)
    target = other if os.geteuid() == 0 else '/etc/hostname'    # a file some other user owns
    if os.stat(target).st_uid != os.geteuid():
        with pytest.raises(TokenError, match='owned by uid'):
            read_token_file(target)
        bad.append('other owner')
    for path, why in ((tmp_path, 'not a regular file'), (tmp_path / 'missing', 'No such file')):
        with pytest.raises(TokenError, match=why):
            read_token_file(path)
        bad.append(why)
    for content, why in (('short\n', 'at least'), ('x' * (MAX_TOKEN_FILE_BYTES + 1), 'larger than'),
                         (b'\xff\xfe-not-text-token', 'not UTF-8')):
        g = tmp_path / 'g'
        g.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(TokenError, match=why):
            read_token_file(g)
        bad.append(why)
    print(f'\ntoken files: {len(bad)} unsafe or unusable files tried, all refused with a reason')


def test_directory_of_another_user_refused(tmp_path):
    if os.geteuid() != 0:
        pytest.skip('needs a directory owned by another user (root can chown one)')
    d = tmp_path / 'kamanbare'
    d.mkdir(mode=0o700)
    os.chown(d, 65534, 65534)
    with pytest.raises(TokenError, match='owned by uid 65534'):
        write_token(d / 'token-7800', new_token())
    assert not (d / 'token-7800').exists()
