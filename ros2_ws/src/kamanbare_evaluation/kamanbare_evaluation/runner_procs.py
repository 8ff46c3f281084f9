"""Process supervision for the runner, without ROS: start, prefix output, restart, stop.

Every node is its own process in its own session (so a Ctrl-C in the terminal reaches only the
runner, which then stops the graph in order), with ``PR_SET_PDEATHSIG`` so that even a runner
killed with SIGKILL takes its children with it. Each output line goes to the terminal prefixed with
the node's name and, unprefixed, to ``<log_dir>/<name>.log``.

Stopping: every ordinary node gets SIGINT at once (rclpy shuts down cleanly on it), then SIGTERM
and SIGKILL after deadlines; the recorder(s) get SIGINT only after that, so the bag holds the
graph's last messages and is closed properly (metadata.yaml, MCAP summary).
"""

from __future__ import annotations

from collections import deque
import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time

PR_SET_PDEATHSIG = 1
COLORS = (36, 33, 32, 35, 34, 91, 92, 93, 94, 95, 96)


def _die_with_parent():  # runs in the child between fork and exec
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except Exception:  # noqa: BLE001 - not Linux: the runner's own stop still ends the children
        pass


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a live process (and its reaped children) from /proc, or None."""
    try:
        with open(f'/proc/{pid}/stat') as fh:
            fields = fh.read().rsplit(')', 1)[1].split()
    except (OSError, IndexError):
        return None
    return sum(int(x) for x in fields[11:15]) / os.sysconf('SC_CLK_TCK')


def describe_exit(code: int) -> str:
    if code is None:
        return 'running'
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class LinePrefixer:
    """Split a byte stream into lines and prefix each one; a partial line waits for its end."""

    def __init__(self, prefix: str, max_line: int = 16384):
        self.prefix = prefix
        self.max_line = max_line
        self.buf = b''

    def feed(self, data: bytes) -> list:
        self.buf += data
        lines = []
        while True:
            i = self.buf.find(b'\n')
            if i < 0:
                if len(self.buf) > self.max_line:       # a runaway line without newline: cut it
                    lines.append(self._fmt(self.buf[:self.max_line]))
                    self.buf = self.buf[self.max_line:]
                    continue
                break
            lines.append(self._fmt(self.buf[:i]))
            self.buf = self.buf[i + 1:]
        return lines

    def flush(self) -> list:
        rest, self.buf = self.buf, b''
        return [self._fmt(rest)] if rest else []

    def _fmt(self, raw: bytes) -> str:
        text = raw.decode('utf-8', 'replace').rstrip('\r')
        text = text.rsplit('\r', 1)[-1]                # a progress bar's last state
        return f'{self.prefix}{text}'


class Child:
    def __init__(self, name: str, cmd: list, role: str = 'node', policy=None, required: bool = False,
                 ready_log: str | None = None):
        self.name, self.cmd, self.role, self.policy, self.required = name, cmd, role, policy, required
        self.ready_log = re.compile(ready_log) if ready_log else None
        self.proc: subprocess.Popen | None = None
        self.reader: threading.Thread | None = None
        self.restarts = 0
        self.restart_at: float | None = None
        self.log_seen = False
        self.tail = deque(maxlen=30)
        self.exits: list = []
        self.gave_up = False
        self.cpu_s = 0.0          # CPU seconds of the processes that ended, plus the last sample
        self._cpu_live = 0.0

    @property
    def pid(self):
        return self.proc.pid if self.proc else None

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class Supervisor:
    def __init__(self, children: list, env: dict, log_dir, out=None, color: bool | None = None,
                 say=None, clock=time.monotonic, echo: bool = True):
        self.children = children
        self.env = env
        self.log_dir = str(log_dir)
        os.makedirs(self.log_dir, exist_ok=True)
        self.out = out or sys.stdout
        self.color = self.out.isatty() if color is None else color
        self.lock = threading.Lock()
        self.width = max((len(c.name) for c in children), default=4)
        self.events: list = []
        self.stopping = False
        self.failed: str | None = None
        self.clock = clock
        self.echo = echo
        self.t0 = clock()
        self._cpu_at = 0.0
        self.say = say or (lambda msg: self.write_line(f'[run] {msg}'))

    # ---- output ---------------------------------------------------------------------------
    def write_line(self, line: str):
        with self.lock:
            try:
                self.out.write(line + '\n')
                self.out.flush()
            except (OSError, ValueError):
                pass

    def prefix(self, child: Child) -> str:
        p = f'{child.name:<{self.width}} | '
        if self.color:
            col = COLORS[self.children.index(child) % len(COLORS)] if child in self.children else 37
            p = f'\x1b[{col}m{p}\x1b[0m'
        return p

    def _pump(self, child: Child, proc: subprocess.Popen, logfile):
        pre = LinePrefixer(self.prefix(child))
        raw = LinePrefixer('')
        fd = proc.stdout.fileno()
        try:
            while True:
                data = os.read(fd, 65536)
                if not data:
                    break
                logfile.write(data)
                logfile.flush()
                for line, plain in zip(pre.feed(data), raw.feed(data)):
                    self._line(child, line, plain)
            for line, plain in zip(pre.flush(), raw.flush()):
                self._line(child, line, plain)
        finally:
            proc.stdout.close()
            logfile.close()

    def _line(self, child, line, plain):
        child.tail.append(plain)
        if child.ready_log is not None and not child.log_seen and child.ready_log.search(plain):
            child.log_seen = True
        if self.echo:
            self.write_line(line)

    # ---- life cycle -----------------------------------------------------------------------
    def event(self, child: Child, what: str, **extra):
        e = {'t_wall': round(self.clock() - self.t0, 3), 'node': child.name, 'event': what, **extra}
        self.events.append(e)
        return e

    def start(self, child: Child):
        logfile = open(os.path.join(self.log_dir, f'{child.name}.log'), 'ab')
        if child.restarts:
            logfile.write(f'----- restart {child.restarts} -----\n'.encode())
        child.proc = subprocess.Popen(child.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, env=self.env, start_new_session=True,
                                      preexec_fn=_die_with_parent)
        child.restart_at = None
        child.reader = threading.Thread(target=self._pump, args=(child, child.proc, logfile),
                                        name=f'out-{child.name}', daemon=True)
        child.reader.start()
        self.event(child, 'started', pid=child.proc.pid)

    def start_all(self):
        for c in self.children:
            self.start(c)
        self.say('started ' + ', '.join(f'{c.name} ({c.pid})' for c in self.children))

    def sample_cpu(self):
        for c in self.children:
            if c.running():
                v = cpu_seconds(c.pid)
                if v is not None:
                    c._cpu_live = v

    def _bank_cpu(self, c: Child):
        c.cpu_s += c._cpu_live
        c._cpu_live = 0.0

    def cpu_report(self) -> dict:
        """CPU seconds per node (sampled about once a second while running: a lower bound)."""
        return {c.name: round(c.cpu_s + c._cpu_live, 2) for c in self.children}

    def poll(self):
        """Notice ended processes, restart them where the policy says, start due restarts."""
        now = self.clock()
        if now - self._cpu_at >= 1.0:
            self._cpu_at = now
            self.sample_cpu()
        for c in self.children:
            if c.proc is None:
                continue
            if c.restart_at is not None:
                if now >= c.restart_at and not self.stopping:
                    c.restarts += 1
                    self.say(f'restarting {c.name} ({c.restarts}/{c.policy.max_restarts})')
                    self.event(c, 'restart', restarts=c.restarts)
                    self.start(c)
                continue
            code = c.proc.poll()
            if code is None or self.stopping or c.gave_up or (c.exits and c.exits[-1]['pid'] == c.proc.pid):
                continue
            if c.reader is not None:
                c.reader.join(timeout=1.0)
            c.exits.append({'pid': c.proc.pid, 'code': code})
            self._bank_cpu(c)
            self.event(c, 'exited', code=code, how=describe_exit(code))
            tail = ' | '.join(line[:160] for line in list(c.tail)[-3:] if line.strip())
            if c.policy is not None and c.policy.should_restart(code, c.restarts):
                c.restart_at = now + c.policy.delay
                self.say(f'{c.name} ended unexpectedly ({describe_exit(code)}); restarting in '
                         f'{c.policy.delay:g} s (policy {c.policy.mode}, {c.restarts}/{c.policy.max_restarts} '
                         f'restarts so far). Last output: {tail}')
            else:
                c.gave_up = True
                why = ('restart policy never' if c.policy is None or c.policy.mode == 'never'
                       else f'{c.restarts} restarts used' if c.restarts >= c.policy.max_restarts
                       else f'policy {c.policy.mode}')
                self.say(f'{c.name} ended ({describe_exit(code)}), not restarted ({why}). Last output: {tail}')
                self.event(c, 'gave_up', code=code)
                if c.required:
                    self.failed = f'{c.name} ended ({describe_exit(code)})'

    def alive(self) -> list:
        return [c for c in self.children if c.running()]

    def _signal_group(self, group: list, sig):
        for c in group:
            if c.running():
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:
                    pass

    def _wait(self, group: list, deadline: float) -> list:
        while self.clock() < deadline:
            if not any(c.running() for c in group):
                return []
            time.sleep(0.05)
        return [c for c in group if c.running()]

    def stop(self, grace: float = 5.0, term: float = 2.0, recorder_grace: float = 15.0) -> dict:
        """Stop every process: nodes first (SIGINT, SIGTERM after ``grace``, SIGKILL after ``term``
        more), then the recorders the same way with ``recorder_grace``. Returns name -> how it ended."""
        self.sample_cpu()
        self.stopping = True
        t_start = self.clock()
        nodes = [c for c in self.children if c.role != 'recorder']
        recorders = [c for c in self.children if c.role == 'recorder']
        how = {}
        for group, first_wait in ((nodes, grace), (recorders, recorder_grace)):
            for c in group:
                c.restart_at = None
            self._signal_group(group, signal.SIGINT)
            left = self._wait(group, self.clock() + first_wait)
            if left:
                self.say('still running after SIGINT, sending SIGTERM: ' + ', '.join(c.name for c in left))
                self._signal_group(left, signal.SIGTERM)
                left = self._wait(left, self.clock() + term)
            if left:
                self.say('still running after SIGTERM, sending SIGKILL: ' + ', '.join(c.name for c in left))
                self._signal_group(left, signal.SIGKILL)
                self._wait(left, self.clock() + 5.0)
            for c in group:
                if c.proc is None:
                    continue
                code = c.proc.wait()
                forced = 'SIGKILL' if c in left else None
                how[c.name] = describe_exit(code) + (' (after SIGKILL)' if forced and code != -signal.SIGKILL else '')
                if c.reader is not None:
                    c.reader.join(timeout=2.0)
                self.event(c, 'stopped', code=code, how=how[c.name])
        self.say(f'all processes stopped in {self.clock() - t_start:.1f} s: '
                 + ', '.join(f'{k} {v}' for k, v in how.items()))
        return how
