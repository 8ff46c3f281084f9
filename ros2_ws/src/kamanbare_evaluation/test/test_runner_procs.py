"""The runner's process supervision, log prefixing and mission stepping, with small stand-in processes."""

import io
import os
import signal
import sys
import time

import pytest

from kamanbare_bringup.graph import RestartPolicy, Step
from kamanbare_evaluation.runner_mission import ABORTED, SUCCEEDED, Call, MissionDriver
from kamanbare_evaluation.runner_procs import Child, LinePrefixer, Supervisor, describe_exit
import kamanbare_testing as kt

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
    """kamanbare_testing.wait_for, polling the supervisor (restarts, exits) between checks."""
    return kt.wait_for(pred, timeout, what, on_poll=None if sup is None else lambda: (time.sleep(0.05), sup.poll()))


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
    code = ('import io, sys; from kamanbare_evaluation.runner_procs import Child, Supervisor\n'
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

class FakeClient:
    """Mission Control's actions and services as the driver sees them: every request is kept, and the
    test answers it by filling in its Call."""

    def __init__(self):
        self.sent, self.canceled = [], []

    def send_goal(self, command, args, now):
        self.sent.append(Call(command, args, now))
        return self.sent[-1]

    call = send_goal

    def cancel(self, call):
        self.canceled.append(call)

    def available(self, command):
        return self.up

    up = True


def accept(call, **end):
    call.accepted = True
    if end:
        call.done = True
        for k, v in end.items():
            setattr(call, k, v)


def test_mission_driver_goals_and_service_steps():
    c = FakeClient()
    steps = [Step('set_gait', {'gait': 'walk', 'speed': 0.05}, timeout=5.0),
             Step('climb_to', {'height': 0.2}, ('holding',), timeout=50.0, target_tolerance=0.05),
             Step('inspect', {}, ('holding',), inspections=1, timeout=10.0),
             Step('stop', {}, ('idle',), timeout=5.0, always=True)]
    d = MissionDriver(steps, c, log=lambda m: None)
    d.update(10.0)
    assert [(x.command, x.args) for x in c.sent] == [('set_gait', {'gait': 'walk', 'speed': 0.05})]
    accept(c.sent[-1], status=SUCCEEDED, message='gait walk at 0.05 m/s')
    d.update(10.1)
    assert d.index == 1 and c.sent[-1].command == 'climb_to' and c.sent[-1].args == {'height': 0.2}
    accept(c.sent[-1])
    c.sent[-1].feedback = {'state': 'climbing', 'height': 0.1}
    d.update(11.0)
    assert d.index == 1                                   # accepted, still running
    accept(c.sent[-1], status=SUCCEEDED, state='holding', height=0.19, message='reached 0.2 m')
    d.update(12.0)
    assert d.index == 2 and d.results[1]['ok'] and 'height 0.190 m' in d.results[1]['message']
    accept(c.sent[-1], status=SUCCEEDED, state='holding', message='inspection done: sample taken')
    d.update(12.5)
    accept(c.sent[-1], status=SUCCEEDED, state='idle', message='standing still')
    d.update(12.6)
    assert d.done and not d.failed and [r['ok'] for r in d.results] == [True, True, True, True]


def test_mission_driver_failure_keeps_the_reason_and_skips_to_the_always_steps():
    c = FakeClient()
    steps = [Step('climb_to', {'height': 1.0}, ('holding',), timeout=5.0),
             Step('inspect', {}, ('holding',), inspections=1),
             Step('descend', {'height': 0.0}, ('idle',), timeout=5.0, always=True),
             Step('stop', {}, ('idle',), always=True)]
    d = MissionDriver(steps, c, log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1])
    c.sent[-1].feedback = {'state': 'climbing', 'height': 0.25}
    d.update(1.0)
    d.update(6.0)                                         # timed out: the goal is canceled
    assert c.canceled == [c.sent[0]]
    assert d.results[0]['ok'] is False and 'timed out' in d.results[0]['message'] and '0.250 m' in d.results[0][
        'message']
    assert d.results[1]['ok'] is None                     # inspect skipped
    assert c.sent[-1].command == 'descend'
    accept(c.sent[-1], status=ABORTED, state='idle', message="refused: on the ground: nothing to descend")
    d.update(6.1)
    assert d.results[2]['ok'] is False and d.results[2]['message'] == \
        'aborted: refused: on the ground: nothing to descend'
    c.sent[-1].accepted, c.sent[-1].done, c.sent[-1].message = False, True, 'in fault (battery critical)'
    d.update(6.2)
    assert d.done and d.failed and d.results[3]['message'] == 'refused: in fault (battery critical)'
    assert [r['command'] for r in d.results] == ['climb_to', 'inspect', 'descend', 'stop']


def test_mission_driver_rejected_goal_and_fault():
    c = FakeClient()
    d = MissionDriver([Step('climb_to', {'height': 1.0}, ('holding',), timeout=50.0)], c, log=lambda m: None)
    d.update(0.0)
    c.sent[-1].accepted, c.sent[-1].message = False, 'out of bounds'
    d.update(0.1)
    assert d.done and d.failed and d.results[0]['message'] == 'rejected: out of bounds'
    c = FakeClient()
    d = MissionDriver([Step('climb_to', {'height': 1.0}, ('holding',), timeout=50.0, retries=2)], c,
                      log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1], status=ABORTED, state='fault', message='fault: general_control silent for 1.2 s')
    d.update(1.0)
    assert d.done and d.failed and 'general_control silent' in d.results[0]['message'] and len(c.sent) == 1


def test_mission_driver_retries_a_climb_that_mission_control_held_short():
    c = FakeClient()
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0, target_tolerance=0.05, retries=1)
    d = MissionDriver([st], c, log=lambda m: None, retry_delay=2.0)
    d.update(0.0)
    accept(c.sent[-1], status=ABORTED, state='holding', height=0.21,
           message='holding: general_control: support: searching')
    d.update(3.0)
    assert not d.done and len(c.sent) == 1                # held short: a retry after the delay
    d.update(4.0)
    assert len(c.sent) == 1
    d.update(5.1)
    assert len(c.sent) == 2 and c.sent[-1].command == 'climb_to'
    accept(c.sent[-1], status=SUCCEEDED, state='holding', height=0.29, message='reached 0.3 m')
    d.update(9.0)
    assert d.done and not d.failed and 'after 1 retries' in d.results[0]['message']


def test_mission_driver_fails_a_climb_held_short_after_its_retries():
    c = FakeClient()
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0, target_tolerance=0.05, retries=0)
    d = MissionDriver([st], c, log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1], status=ABORTED, state='holding', height=0.2, message='holding: general_control: obstacle')
    d.update(3.0)
    assert d.done and d.failed and d.results[0]['message'] == 'aborted: holding: general_control: obstacle'
    # a success outside the step's tolerance fails it too
    c = FakeClient()
    d = MissionDriver([st], c, log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1], status=SUCCEEDED, state='holding', height=0.2, message='reached 0.3 m')
    d.update(1.0)
    assert d.failed and d.results[0]['message'] == 'holding at 0.200 m, target 0.3 m: reached 0.3 m'


def test_mission_driver_sends_a_request_again_that_got_no_answer():
    """Mission Control was down when the request went out (restarted, it resumed but never saw it)."""
    c = FakeClient()
    st = Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0)
    d = MissionDriver([st], c, log=lambda m: None, resend_after=5.0)
    d.update(0.0)
    d.update(4.0)
    assert len(c.sent) == 1
    d.update(5.5)
    assert len(c.sent) == 2 and c.sent[1].command == 'climb_to'
    accept(c.sent[-1], status=SUCCEEDED, state='holding', height=0.3, message='reached 0.3 m')
    d.update(9.0)
    assert d.done and not d.failed
    c2 = FakeClient()
    d2 = MissionDriver([st], c2, log=lambda m: None, resend_after=1.0)
    for t in range(0, 60):                       # never more than MAX_RESENDS, then the step's timeout
        d2.update(float(t))
    assert len(c2.sent) == 1 + 3 and d2.done and d2.failed and 'timed out' in d2.results[0]['message']


def test_mission_driver_sends_a_lost_goal_again_once_mission_control_is_back():
    c = FakeClient()
    d = MissionDriver([Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0)], c, log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1])
    d.update(1.0)
    c.sent[-1].lost, c.up = True, False                 # Mission Control killed: its goal is gone
    d.update(2.0)
    assert len(c.sent) == 1                             # nothing to send it to yet
    c.up = True
    d.update(3.0)
    assert len(c.sent) == 2 and c.sent[-1].args == {'height': 0.3}
    accept(c.sent[-1], status=SUCCEEDED, state='holding', height=0.3, message='reached 0.3 m')
    d.update(9.0)
    assert d.done and not d.failed
    # the restart seen in Mission Control's status (its action server may look alive for a while)
    c = FakeClient()
    d = MissionDriver([Step('climb_to', {'height': 0.3}, ('holding',), timeout=50.0)], c, log=lambda m: None)
    d.update(0.0)
    accept(c.sent[-1])
    d.update(4.0, [{'state': 'climbing', 'stamp': 3.5, 'reason': 'resumed after a restart (climb_to 0.3 m)'}])
    assert len(c.sent) == 2


def test_cpu_accounting_of_a_busy_child(tmp_path):
    from kamanbare_evaluation.runner_procs import cpu_seconds
    assert cpu_seconds(2 ** 22 + 12345) is None
    busy = Child('busy', [PY, '-c', 'import time\nt = time.process_time()\nwhile time.process_time() - t < 2.0: pass'])
    sup = Supervisor([busy], env(), tmp_path, out=io.StringIO())
    sup.start_all()
    wait_for(lambda: busy.gave_up, what='the busy child to end', sup=sup)
    assert 0.8 <= sup.cpu_report()["busy"] <= 6.0, sup.cpu_report()  # sampled each second: a lower bound


