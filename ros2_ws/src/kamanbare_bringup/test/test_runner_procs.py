"""The runner's process supervision, log prefixing and mission stepping, with small stand-in processes."""

import io
import json
import os
import signal
import sys
import time

import pytest

from kamanbare_bringup.graph import RestartPolicy, Step
from kamanbare_bringup.runner_mission import MissionDriver
from kamanbare_bringup.runner_procs import Child, LinePrefixer, Supervisor, describe_exit

PY = sys.executable


def env():
    e = dict(os.environ)
    e.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    e['PYTHONUNBUFFERED'] = '1'
    return e


# ---- log prefixing ---------------------------------------------------------------------------

def test_prefixer_splits_lines_and_keeps_partial_ones():
    p = LinePrefixer('sim | ')
    assert p.feed(b'one\ntw') == ['sim | one']
    assert p.feed(b'o\r\nthree\n') == ['sim | two', 'sim | three']
    assert p.feed(b'tail') == []
    assert p.flush() == ['sim | tail']
    assert p.flush() == []


def test_prefixer_survives_bad_utf8_progress_bars_and_runaway_lines():
    p = LinePrefixer('> ', max_line=10)
    assert p.feed(b'caf\xc3\xa9 \xff\n') == ['> caf\u00e9 \ufffd']
    assert p.feed(b'10%\r50%\r100%\n') == ['> 100%']
    out = p.feed(b'x' * 25)
    assert out == ['> ' + 'x' * 10, '> ' + 'x' * 10] and p.flush() == ['> ' + 'x' * 5]


def test_describe_exit():
    assert describe_exit(0) == 'exit code 0'
    assert describe_exit(-9) == 'killed by SIGKILL'


# ---- supervisor ------------------------------------------------------------------------------

def wait_for(pred, timeout=20.0, what='condition', sup=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sup is not None:
            sup.poll()
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f'timed out waiting for {what}')


def test_output_is_prefixed_and_logged(tmp_path):
    out = io.StringIO()
    a = Child('alpha', [PY, '-c', 'print("hello"); import sys; print("oops", file=sys.stderr)'])
    b = Child('beta_long', [PY, '-c', 'print("partial", end="")'])
    sup = Supervisor([a, b], env(), tmp_path / 'logs', out=out, color=False)
    sup.start_all()
    wait_for(lambda: not sup.alive() and all(not c.reader.is_alive() for c in (a, b)), what='children to end',
             sup=sup)
    lines = out.getvalue().splitlines()
    assert 'alpha     | hello' in lines and 'alpha     | oops' in lines
    assert 'beta_long | partial' in lines
    assert (tmp_path / 'logs' / 'alpha.log').read_text().splitlines() == ['hello', 'oops']
    assert [e['event'] for e in sup.events if e['node'] == 'alpha'][:2] == ['started', 'exited']


def test_a_crashed_node_is_restarted_until_its_policy_gives_up(tmp_path):
    out = io.StringIO()
    crash = Child('crasher', [PY, '-c', 'print("up"); raise SystemExit(3)'],
                  policy=RestartPolicy('on-failure', max_restarts=2, delay=0.1))
    clean = Child('clean', [PY, '-c', 'pass'], policy=RestartPolicy('on-failure', max_restarts=2, delay=0.1))
    sup = Supervisor([crash, clean], env(), tmp_path, out=out, color=False)
    sup.start_all()
    wait_for(lambda: crash.gave_up and clean.gave_up, what='the restarts to end', sup=sup)
    assert crash.restarts == 2 and clean.restarts == 0
    text = out.getvalue()
    assert 'crasher ended unexpectedly (exit code 3); restarting in 0.1 s' in text
    assert 'crasher ended (exit code 3), not restarted (2 restarts used)' in text
    assert 'clean ended (exit code 0), not restarted (policy on-failure)' in text
    assert (tmp_path / 'crasher.log').read_text().count('up') == 3
    assert sup.failed is None


def test_a_required_node_that_ends_fails_the_run(tmp_path):
    sim = Child('sim', [PY, '-c', 'raise SystemExit(2)'], policy=RestartPolicy('never'), required=True)
    sup = Supervisor([sim], env(), tmp_path, out=io.StringIO())
    sup.start_all()
    wait_for(lambda: sup.failed is not None, what='the failure', sup=sup)
    assert sup.failed == 'sim ended (exit code 2)'


STOPPER = r'''
import signal, sys, time
name, path, ignore = sys.argv[1], sys.argv[2], sys.argv[3] == '1'
def handler(sig, frame):
    open(path, 'a').write(f'{name} {time.monotonic()}\n')
    if not ignore:
        sys.exit(0)
signal.signal(signal.SIGINT, handler)
signal.signal(signal.SIGTERM, handler)
print('ready', flush=True)
while True:
    time.sleep(0.05)
'''


def test_stop_ends_nodes_first_then_the_recorder_and_escalates(tmp_path):
    marks = tmp_path / 'marks'
    nodes = [Child(f'node{i}', [PY, '-c', STOPPER, f'node{i}', str(marks), '0'], ready_log='^ready') for i in range(3)]
    stubborn = Child('stubborn', [PY, '-c', STOPPER, 'stubborn', str(marks), '1'], ready_log='^ready')
    rec = Child('recorder', [PY, '-c', STOPPER, 'recorder', str(marks), '0'], role='recorder', ready_log='^ready')
    sup = Supervisor([rec, *nodes, stubborn], env(), tmp_path, out=io.StringIO())
    sup.start_all()
    try:
        wait_for(lambda: all(c.log_seen for c in sup.children), what='the children to start', sup=sup)
    except BaseException:
        sup.stop(grace=0.5, term=0.5, recorder_grace=0.5)  # a failed start leaves no process behind
        raise
    pids = [c.pid for c in sup.children]
    t0 = time.monotonic()
    how = sup.stop(grace=1.0, term=0.5, recorder_grace=5.0)
    assert time.monotonic() - t0 < 6.0
    assert how['stubborn'] == 'killed by SIGKILL'
    assert how['recorder'] == 'exit code 0' and all(how[f'node{i}'] == 'exit code 0' for i in range(3))
    order = {line.split()[0]: float(line.split()[1]) for line in marks.read_text().splitlines()}
    assert order['recorder'] > max(order[f'node{i}'] for i in range(3))
    assert order['recorder'] > order['stubborn']
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    sup.poll()                                   # nothing is restarted after a stop
    assert not sup.alive()


def test_children_die_with_a_killed_runner(tmp_path):
    """PR_SET_PDEATHSIG: a SIGKILLed runner takes its children with it."""
    code = ('import io, sys; from kamanbare_bringup.runner_procs import Child, Supervisor\n'
            f'child = Child("sleeper", [{PY!r}, "-c", "import time; time.sleep(60)"])\n'
            f'sup = Supervisor([child], {{}}, {str(tmp_path)!r})\n'
            'sup.start_all(); print(sup.children[0].pid, flush=True)\n'
            'import time; time.sleep(60)\n')
    import subprocess
    runner = subprocess.Popen([PY, '-c', code], stdout=subprocess.PIPE, text=True, env=env())
    try:
        line = ''
        while not line.strip().isdigit():
            line = runner.stdout.readline()
            assert line, 'the stand-in runner ended early'
        child = int(line)
        os.kill(child, 0)
        runner.kill()
        runner.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            try:   # reap it if it became ours (it is not: it was the killed runner's)
                os.waitpid(child, os.WNOHANG)
            except ChildProcessError:
                pass
            time.sleep(0.05)
        else:
            os.kill(child, signal.SIGKILL)
            raise AssertionError('the child outlived its killed runner')
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()


# ---- mission driver --------------------------------------------------------------------------

def status(state, t, inspections=0, height=0.0):
    return {'state': state, 'stamp': t, 'inspections': inspections, 'height_m': height, 'reason': ''}


def reply(sent, state, ok=True):
    rid = json.loads(sent)['id']
    if ok:
        return {rid: {'id': rid, 'result': {'accepted': True, 'state': state, 'message': 'fine'}}}
    return {rid: {'id': rid, 'error': {'code': 'refused', 'message': 'no way'}}}


def test_mission_driver_waits_for_the_commands_own_state_change():
    sent = []
    steps = [Step('climb_to', {'height': 0.2}, ('holding',), timeout=50.0),
             Step('inspect', {}, ('holding',), inspections=1, timeout=10.0),
             Step('stop', {}, ('idle',), timeout=5.0, always=True)]
    d = MissionDriver(steps, sent.append, log=lambda m: None)
    replies = {}
    d.update(10.0, [status('holding', 9.9, height=0.1)], replies)
    assert json.loads(sent[-1]) == {'id': 'run-1', 'command': 'climb_to', 'args': {'height': 0.2}}
    replies.update(reply(sent[-1], 'climbing'))
    d.update(10.1, [status('holding', 10.05, height=0.1)], replies)       # a status from before the command
    assert d.index == 0
    d.update(11.0, [status('climbing', 10.2), status('holding', 12.0, height=0.2)], replies)
    assert d.index == 1 and d.results[0]['ok'] and len(sent) == 2
    replies.update(reply(sent[-1], 'inspecting'))
    d.update(12.5, [status('holding', 12.4, inspections=0)], replies)     # still the old holding
    assert d.index == 1
    d.update(12.6, [status('inspecting', 12.5), status('holding', 12.7, inspections=1)], replies)
    assert d.index == 2
    replies.update(reply(sent[-1], 'idle'))
    d.update(12.8, [], replies)
    assert d.done and not d.failed and [r['ok'] for r in d.results] == [True, True, True]


def test_mission_driver_failure_skips_to_the_always_steps():
    sent = []
    steps = [Step('climb_to', {'height': 1.0}, ('holding',), timeout=5.0),
             Step('inspect', {}, ('holding',), inspections=1),
             Step('descend', {'height': 0.0}, ('idle',), timeout=5.0, always=True),
             Step('stop', {}, ('idle',), always=True)]
    d = MissionDriver(steps, sent.append, log=lambda m: None)
    replies = {}
    d.update(0.0, [status('idle', 0.0)], replies)
    replies.update(reply(sent[-1], 'climbing'))
    d.update(1.0, [status('climbing', 0.5)], replies)
    d.update(6.0, [status('climbing', 5.9)], replies)                     # timed out
    assert d.results[0]['ok'] is False and 'timed out' in d.results[0]['message']
    assert d.results[1]['ok'] is None                                     # inspect skipped
    assert json.loads(sent[-1])['command'] == 'descend'
    replies.update(reply(sent[-1], 'idle', ok=False))                     # refused
    d.update(6.1, [], replies)
    assert d.results[2]['ok'] is False and 'no way' in d.results[2]['message']
    replies.update(reply(sent[-1], 'idle'))
    d.update(6.2, [], replies)
    assert d.done and d.failed and [r['command'] for r in d.results] == ['climb_to', 'inspect', 'descend', 'stop']


def test_mission_driver_fault_fails_the_step():
    sent = []
    d = MissionDriver([Step('climb_to', {'height': 1.0}, ('holding',), timeout=50.0)], sent.append, log=lambda m: None)
    replies = {}
    d.update(0.0, [], replies)
    replies.update(reply(sent[-1], 'climbing'))
    d.update(1.0, [status('climbing', 0.5), dict(status('fault', 0.9), reason='general_control silent')], replies)
    assert d.done and d.failed and 'general_control silent' in d.results[0]['message']


def test_cpu_accounting_of_a_busy_child(tmp_path):
    from kamanbare_bringup.runner_procs import cpu_seconds
    assert cpu_seconds(2 ** 22 + 12345) is None
    busy = Child('busy', [PY, '-c', 'import time\nt = time.process_time()\nwhile time.process_time() - t < 2.0: pass'])
    sup = Supervisor([busy], env(), tmp_path, out=io.StringIO())
    sup.start_all()
    wait_for(lambda: busy.gave_up, what='the busy child to end', sup=sup)
    assert 0.8 <= sup.cpu_report()["busy"] <= 6.0, sup.cpu_report()  # sampled each second: a lower bound


def test_mission_driver_retries_a_climb_that_mission_control_held_short():
    sent = []
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0, target_tolerance=0.05, retries=1)
    d = MissionDriver([st], sent.append, log=lambda m: None, retry_delay=2.0)
    replies = {}
    d.update(0.0, [status('holding', 0.0, height=0.1)], replies)
    replies.update(reply(sent[-1], 'climbing'))
    short = dict(status('holding', 3.0, height=0.21), reason='general_control: support: searching')
    d.update(3.0, [status('climbing', 1.0), short], replies)
    assert not d.done and len(sent) == 1                      # held short: a retry after the delay
    d.update(4.0, [], replies)
    assert len(sent) == 1
    d.update(5.1, [], replies)
    assert len(sent) == 2 and json.loads(sent[-1])['command'] == 'climb_to'
    replies.update(reply(sent[-1], 'climbing'))
    d.update(6.0, [status('climbing', 5.5), status('holding', 9.0, height=0.29)], replies)
    assert d.done and not d.failed and 'after 1 retries' in d.results[0]['message']


def test_mission_driver_fails_a_climb_held_short_after_its_retries():
    sent = []
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0, target_tolerance=0.05, retries=0)
    d = MissionDriver([st], sent.append, log=lambda m: None)
    replies = {}
    d.update(0.0, [], replies)
    replies.update(reply(sent[-1], 'climbing'))
    d.update(3.0, [status('climbing', 1.0), dict(status('holding', 3.0, height=0.2), reason='obstacle')], replies)
    assert d.done and d.failed
    assert d.results[0]['message'] == 'holding at 0.200 m, target 0.3 m: obstacle'


def test_mission_driver_sends_a_request_again_that_got_no_reply():
    """Mission Control was down when the request went out (restarted, it resumed but never saw it)."""
    sent = []
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0)
    d = MissionDriver([st], sent.append, log=lambda m: None, resend_after=5.0)
    replies = {}
    d.update(0.0, [status('holding', 0.0, height=0.1)], replies)
    d.update(4.0, [], replies)
    assert len(sent) == 1
    d.update(5.5, [], replies)
    assert len(sent) == 2 and json.loads(sent[1])['id'] == 'run-2' and json.loads(sent[1])['command'] == 'climb_to'
    replies.update(reply(sent[-1], 'climbing'))
    d.update(6.0, [status('climbing', 5.8), status('holding', 9.0, height=0.3)], replies)
    assert d.done and not d.failed
    d2 = MissionDriver([st], sent.append, log=lambda m: None, resend_after=1.0)
    n = len(sent)
    for t in range(0, 60):                       # never more than MAX_RESENDS, then the step's timeout
        d2.update(float(t), [], {})
    assert len(sent) - n == 1 + 3 and d2.done and d2.failed and 'timed out' in d2.results[0]['message']
