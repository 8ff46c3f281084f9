"""Throughput of the tuning and sweep machinery, against baselines in the same run.

1. CPG candidates evaluated per second (integrate 10 s of the 8-neuron network at 2 ms RK4 steps
   from the paper-like start, then measure period, amplitude, lags and transient with
   ``analysis.analyse``): 64 candidates as one batch (``kamanbare_tuning.batch.BatchCpg``) against
   one ``MatsuokaNetwork`` at a time (8 candidates).
2. Offline scenario runs per minute (wall, 4 s of sim time each, 6 runs) through the execution
   layer: the local pool of 2 processes against two Ray workers (a local Ray instance with 2 CPUs;
   its start-up time is reported apart and not counted).

Prints 'BENCH {json}' rows for scripts/bench.
"""

import json
import time

import numpy as np

from kamanbare_general_control.matsuoka import MatsuokaNetwork
from kamanbare_general_control.network import PRESETS, outputs, paper_like_state, paper_weights
from kamanbare_tuning.cpg import CpgTarget, Encoding, Measured, measure

DURATION, DT, EVERY = 10.0, 2e-3, 5


def candidates(m, seed=0):
    enc = Encoding(PRESETS['paper-tuned'])
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < m:
        cfg, violation = enc.decode(rng.uniform(0.2, 0.8, 6))
        if violation == 0.0:
            out.append(cfg)
    return out


def one_at_a_time(configs):
    res = []
    for c in configs:
        net = MatsuokaNetwork(paper_weights(c.a, c.c), c.params)
        net.set_state(*paper_like_state())
        t, U, _V = net.simulate(DURATION, DT, record_every=EVERY)
        res.append(Measured.of(t, outputs(U)))
    return res


def row(**kw):
    print('BENCH ' + json.dumps(kw), flush=True)


def bench_cpg():
    target = CpgTarget(2.0, 0.3, (0, 0.75, 0.5, 0.25))
    batch_c = candidates(64)
    t0 = time.perf_counter()
    ms, _ = measure(batch_c, target, DURATION, DT, record_every=EVERY)
    batch_rate = len(batch_c) / (time.perf_counter() - t0)
    single_c = batch_c[:8]
    t0 = time.perf_counter()
    ref = one_at_a_time(single_c)
    single_rate = len(single_c) / (time.perf_counter() - t0)
    same = all(abs(a.period - b.period) < 1e-9 if a.oscillating else not b.oscillating for a, b in zip(ms, ref))
    print(f'batch and one-at-a-time measurements agree on the first 8 candidates: {same}')
    row(figure='CPG candidates evaluated per second (batch of 64, 10 s each)', value=round(batch_rate, 1),
        unit='candidates/s', baseline=round(single_rate, 2), baseline_name='one MatsuokaNetwork at a time',
        ratio=round(batch_rate / single_rate, 1), target='>= 5x', met=batch_rate / single_rate >= 5)


def bench_offline():
    from kamanbare_tuning import sweep
    from kamanbare_tuning.execution import LocalExecutor, RayExecutor
    cases = sweep.make_cases(['wall'], [0, 1, 2], {'stride': [0.06, 0.08]}, duration=4.0)
    with LocalExecutor(2) as ex:
        ex.map(sweep.run_case, cases[:2], progress=False)       # start the pool's processes
        t0 = time.perf_counter()
        local = ex.map(sweep.run_case, cases, progress=False)
        local_rate = len(cases) / (time.perf_counter() - t0) * 60
    try:
        import ray  # noqa: F401
    except ImportError:
        print('Ray is not installed: no Ray figure')
        row(figure='offline runs per minute, local pool of 2 (wall, 4 s)', value=round(local_rate, 1),
            unit='runs/min', baseline=None, baseline_name='', ratio=None, target='', met=None)
        return
    t0 = time.perf_counter()
    with RayExecutor('local:2') as ex:
        start = time.perf_counter() - t0
        ex.map(sweep.run_case, cases[:2], progress=False)       # start both workers
        t0 = time.perf_counter()
        remote = ex.map(sweep.run_case, cases, progress=False)
        ray_rate = len(cases) / (time.perf_counter() - t0) * 60
    same = all(a['speed_mps'] == b['speed_mps'] for a, b in zip(local, remote))
    print(f'Ray start-up {start:.1f} s; local and Ray rows agree: {same}')
    row(figure='offline runs per minute, 2 Ray workers (wall, 4 s)', value=round(ray_rate, 1), unit='runs/min',
        baseline=round(local_rate, 1), baseline_name='local pool of 2 processes', ratio=round(ray_rate / local_rate, 2),
        target='>= 0.8x (Ray overhead small)', met=ray_rate / local_rate >= 0.8)


if __name__ == '__main__':
    bench_cpg()
    bench_offline()
