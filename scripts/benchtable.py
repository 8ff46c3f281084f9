"""Run the project's benchmark scripts and print their rows as one table.

A benchmark script prints rows on stdout as ``BENCH {"figure": ..., "value": ..., "unit": ...,
"baseline": ..., "baseline_name": ..., "ratio": ..., "target": ...}``; ``ratio`` is how many times
better than the baseline (the script says which way is better), ``target`` a human-readable goal
such as ">= 10x" or "p99 < 2 ms" and ``met`` true/false/null. Anything else it prints is shown as is.
"""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def fmt(x):
    if isinstance(x, float):
        return f'{x:.4g}'
    return '' if x is None else str(x)


def main(argv):
    scripts = sorted(glob.glob(os.path.join(ROOT, 'ros2_ws', 'src', '*', 'bench', 'bench_*.py')))
    if argv:
        scripts = [s for s in scripts if any(a in s for a in argv)]
    if not scripts:
        print('no benchmark scripts found', file=sys.stderr)
        return 1
    rows, failures = [], []
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    for script in scripts:
        name = os.path.relpath(script, ROOT)
        print(f'== {name}', flush=True)
        proc = subprocess.run([sys.executable, script], capture_output=True, text=True, env=env)
        for line in proc.stdout.splitlines():
            if line.startswith('BENCH '):
                row = json.loads(line[6:])
                row['script'] = os.path.basename(script)
                rows.append(row)
            else:
                print('   ' + line)
        if proc.returncode != 0:
            failures.append(name)
            print(proc.stderr[-3000:], file=sys.stderr)
    cols = ['figure', 'value', 'unit', 'baseline', 'baseline_name', 'ratio', 'target', 'met']
    table = [[fmt(r.get(c)) for c in cols] for r in rows]
    widths = [max(len(c), *(len(t[i]) for t in table)) if table else len(c) for i, c in enumerate(cols)]
    print(f'\nmachine: {os.cpu_count()} cores, Python {sys.version.split()[0]}')
    print('  '.join(c.ljust(w) for c, w in zip(cols, widths)))
    print('  '.join('-' * w for w in widths))
    for t in table:
        print('  '.join(v.ljust(w) for v, w in zip(t, widths)))
    if failures:
        print('failed: ' + ', '.join(failures), file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
