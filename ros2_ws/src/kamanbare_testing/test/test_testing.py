"""The shared test support: wait_for, the executable lookup, processes ended by PID."""

import sys

import pytest

import kamanbare_testing as kt


def test_wait_for_returns_the_first_true_value_and_names_what_timed_out():
    calls = []

    def pred():
        calls.append(1)
        return len(calls) >= 3 and 'ready'
    assert kt.wait_for(pred, 10, 'three calls', poll=0.001) == 'ready'
    assert len(calls) == 3
    with pytest.raises(AssertionError, match='timed out after 0.05 s waiting for never'):
        kt.wait_for(lambda: False, 0.05, 'never', poll=0.01)


def test_wait_for_checks_once_more_at_the_deadline():
    assert kt.wait_for(lambda: 7, 0, 'at once') == 7


def test_executable_names_the_missing_package(monkeypatch, tmp_path):
    (tmp_path / 'lib' / 'pkg').mkdir(parents=True)
    (tmp_path / 'lib' / 'pkg' / 'tool').write_text('')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert kt.executable('pkg', 'tool') == [str(tmp_path / 'lib' / 'pkg' / 'tool')]
    with pytest.raises(kt.ExecutableMissing, match='pkg/nope is not installed'):
        kt.executable('pkg', 'nope')


def test_processes_end_what_they_started_by_signal(tmp_path):
    procs = kt.Processes(tmp_path)
    # ignores SIGINT: ended by the SIGTERM that follows
    p = procs.start([sys.executable, '-c', 'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
                     'print("up", flush=True); time.sleep(60)'], name='stubborn')
    p.wait_output('up', 30)
    assert p.stop(timeout=2) == -15
    q = procs.start([sys.executable, '-c', 'print("done")'], name='quick')
    assert q.wait_output('done', 30) and q.proc.wait(30) == 0
    with pytest.raises(AssertionError, match='ended .* before printing'):
        procs.start([sys.executable, '-c', 'pass'], name='silent').wait_output('never printed', 30)
    assert [x.name for x in procs.stop_all()] == ['silent', 'quick', 'stubborn']
