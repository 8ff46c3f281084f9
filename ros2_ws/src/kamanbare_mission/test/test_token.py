"""Where Communication's shared token comes from, and that it is never logged."""

import os
import stat

from kamanbare_mission.communication_node import load_token


class Log:
    def __init__(self):
        self.lines = []

    def info(self, msg):
        self.lines.append(msg)


def test_file_then_env_then_generated(tmp_path, monkeypatch):
    log = Log()
    f = tmp_path / 'tok'
    f.write_text('  from-file-token \n')
    monkeypatch.setenv('KB_TEST_TOKEN', 'from-env-token')
    assert load_token(str(f), 'KB_TEST_TOKEN', log) == 'from-file-token'
    assert load_token('', 'KB_TEST_TOKEN', log) == 'from-env-token'
    monkeypatch.delenv('KB_TEST_TOKEN')
    monkeypatch.setenv('XDG_RUNTIME_DIR', str(tmp_path / 'run'))
    generated = load_token('', 'KB_TEST_TOKEN', log)
    path = tmp_path / 'run' / 'kamanbare' / 'token'
    assert len(generated) >= 24 and path.read_text().strip() == generated
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert load_token('', 'KB_TEST_TOKEN', log) == generated          # the second start reuses it
    text = '\n'.join(log.lines)
    assert str(path) in text
    for secret in ('from-file-token', 'from-env-token', generated):
        assert secret not in text
