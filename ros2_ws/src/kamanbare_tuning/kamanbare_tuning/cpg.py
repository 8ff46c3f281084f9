"""Matsuoka CPG parameters for a wanted period, amplitude, gait and transient, by CMA-ES.

The search runs over Tr, Ta, b, u0, a, c (or the subset ``free``; the others keep the start
set's values) inside Matsuoka's oscillation condition ``1 + Tr/Ta < a < 1 + b``
(``kamanbare_general_control.theory``): when ``a`` is free it is searched as a fraction ``s`` of that
interval, ``a = lo + (MARGIN + (1 - 2 MARGIN) s) (hi - lo)``, so every candidate the optimiser sees
satisfies it with a margin; a candidate whose interval is empty (``b <= Tr/Ta``), or whose fixed
``a`` lies outside it, is rejected with a penalty graded by how far it is outside.

Each generation of candidates is integrated as one batch (:class:`kamanbare_tuning.batch.BatchCpg`)
from the same initial state (default: the paper-like constants of
``network.paper_like_state``, what the paper's integrator blocks start from) and measured with
``kamanbare_general_control.analysis.analyse`` (period, amplitude, phase lags, transient: the
definitions are in that module; a run that is settled from its first complete cycle, transient 0
there, gets the start of that cycle, the first upward crossing of H_1, as its transient here, since
the time before it is not judged by any cycle). The cost of a candidate is::

    (dT / (tol_T T*))^2 + (dA / (tol_A A*))^2 + (dlag / tol_lag)^2 + transient term

with dT the period error, dA the largest amplitude error over the four legs, dlag the largest
circular phase-lag error; the transient term is ``transient_weight * transient / T*`` (each period
of transient costs as much as a period error of ``tol_T``) when no transient target is given, and
``10 * max(0, transient - target) / T*`` with one. A network that does not oscillate, or does not
settle within the simulated time, costs more than any that does.

The best candidate is then refined exactly for the period: the Matsuoka equations are invariant
when Tr and Ta are scaled together by k and time by k (``theory.scale_for_period``), so scaling by
target / measured period sets the period without changing the shape of the trajectory from the
same start (its transient scales by the same k), and the result is measured again at the
controller's own integration step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math

import numpy as np

from kamanbare_general_control import theory
from kamanbare_general_control.analysis import analyse, upward_crossings
from kamanbare_general_control.network import GAITS, PRESETS, CpgConfig, gait_phases, paper_like_state

from .batch import PARAM_NAMES, BatchCpg

MARGIN = 0.02                   # fraction of the oscillation interval kept clear at each end
# search ranges (log scale for the positive ones); a is searched inside the oscillation interval
RANGES = {'tr': (0.01, 2.0), 'ta': (0.02, 5.0), 'b': (0.3, 12.0), 'u0': (0.05, 5.0), 'c': (0.0, 3.0)}
LOG = {'tr', 'ta', 'b', 'u0'}
INFEASIBLE = 1e6                # cost of a candidate outside the oscillation condition (plus its distance)
SILENT = 1e5                    # cost of one that does not oscillate
UNSETTLED = 1e4                 # cost of one that oscillates but does not settle in the window


@dataclass
class CpgTarget:
    period: float                         # s
    amplitude: float                      # half peak-to-peak of every H_k
    lags: tuple = GAITS['walk']           # cycles behind LEG1, per leg
    transient: float | None = None        # s; None: as short as possible
    gait: str = 'walk'                    # the coupling pattern (network.paper_weights)

    def validate(self) -> None:
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ValueError(f'target period must be > 0 s, got {self.period}')
        if not (math.isfinite(self.amplitude) and self.amplitude > 0.0):
            raise ValueError(f'target amplitude must be > 0, got {self.amplitude}')
        gait_phases(self.gait)
        if len(self.lags) != 4 or not all(math.isfinite(x) for x in self.lags):
            raise ValueError(f'target phase lags must be 4 numbers (cycles behind LEG1), got {self.lags}')
        if self.transient is not None and not (math.isfinite(self.transient) and self.transient >= 0.0):
            raise ValueError(f'target transient must be >= 0 s, got {self.transient}')


@dataclass
class Weights:
    tol_period: float = 0.01        # relative period error that costs 1
    tol_amplitude: float = 0.02     # relative amplitude error that costs 1
    tol_lag: float = 0.02           # phase-lag error [cycles] that costs 1
    transient: float = 1.0          # cost per target period of transient (no transient target)


@dataclass
class Measured:
    oscillating: bool
    period: float
    amplitude: list
    lags: list
    transient: float
    settled: bool

    @classmethod
    def of(cls, t, h) -> 'Measured':
        r = analyse(t, h)
        if not r.oscillating or not np.all(np.isfinite(h)):
            return cls(False, math.nan, [math.nan] * 4, [math.nan] * 4, math.nan, False)
        settled = math.isfinite(r.transient_time)
        transient = r.transient_time
        if settled and transient == 0.0:        # settled from the first complete cycle: count the time before it
            transient = float(upward_crossings(np.asarray(t), np.asarray(h)[:, 0])[0] - t[0])
        return cls(True, r.period, list(r.amplitude), list(r.phase_lags), transient, settled)


def circ_dist(a, b) -> np.ndarray:
    d = (np.asarray(a, float) - np.asarray(b, float)) % 1.0
    return np.minimum(d, 1.0 - d)


def cost(m: Measured, target: CpgTarget, w: Weights, duration: float) -> float:
    if not m.oscillating:
        return SILENT
    e_t = (m.period - target.period) / (w.tol_period * target.period)
    e_a = float(np.max(np.abs(np.asarray(m.amplitude) - target.amplitude))) / (w.tol_amplitude * target.amplitude)
    e_l = float(np.max(circ_dist(m.lags, target.lags))) / w.tol_lag
    base = e_t * e_t + e_a * e_a + e_l * e_l
    if not m.settled:
        return UNSETTLED + base
    if target.transient is None:
        tr = w.transient * m.transient / target.period
    else:
        tr = 10.0 * max(0.0, m.transient - target.transient) / target.period
    return base + tr


def oscillation_interval(tr, ta, b):
    return 1.0 + tr / ta, 1.0 + b


def inside(cfg: CpgConfig) -> bool:
    return theory.oscillation_condition(cfg.tr, cfg.ta, cfg.b, cfg.a)[0]


class Encoding:
    """Maps the optimiser's x in [0, 1]^d (one coordinate per free parameter) to parameter sets."""

    def __init__(self, start: CpgConfig, free=PARAM_NAMES):
        free = tuple(free)
        bad = [f for f in free if f not in PARAM_NAMES]
        if bad or not free or len(set(free)) != len(free):
            raise ValueError(f'free parameters must be distinct names among {", ".join(PARAM_NAMES)}, got {free}')
        self.free = tuple(p for p in PARAM_NAMES if p in free)
        self.start = start

    def _unit(self, name, value):
        lo, hi = RANGES[name]
        value = min(max(value, lo), hi)
        if name in LOG:
            return math.log(value / lo) / math.log(hi / lo)
        return (value - lo) / (hi - lo)

    def _value(self, name, x):
        lo, hi = RANGES[name]
        x = min(max(float(x), 0.0), 1.0)
        return lo * (hi / lo) ** x if name in LOG else lo + x * (hi - lo)

    def encode(self, cfg: CpgConfig) -> np.ndarray:
        out = []
        for name in self.free:
            if name == 'a':
                lo, hi = oscillation_interval(cfg.tr, cfg.ta, cfg.b)
                s = (cfg.a - lo) / (hi - lo) if hi > lo else 0.5
                out.append(min(max((s - MARGIN) / (1.0 - 2.0 * MARGIN), 0.0), 1.0))
            else:
                out.append(self._unit(name, getattr(cfg, name)))
        return np.array(out)

    def decode(self, x):
        """(CpgConfig, violation): violation 0 inside the oscillation condition, else how far outside."""
        vals = {k: getattr(self.start, k) for k in PARAM_NAMES}
        for name, xi in zip(self.free, x):
            if name != 'a':
                vals[name] = self._value(name, xi)
        lo, hi = oscillation_interval(vals['tr'], vals['ta'], vals['b'])
        if 'a' in self.free:
            s = min(max(float(x[self.free.index('a')]), 0.0), 1.0)
            if hi > lo:
                vals['a'] = lo + (MARGIN + (1.0 - 2.0 * MARGIN) * s) * (hi - lo)
                return CpgConfig(**vals), 0.0
            vals['a'] = lo
            return CpgConfig(**vals), lo - hi + 1e-3
        a = vals['a']
        violation = max(lo - a, a - hi, 0.0) + (1e-3 if not lo < a < hi else 0.0)
        return CpgConfig(**vals), violation


@dataclass
class TuneResult:
    config: CpgConfig
    cost: float
    measured: Measured
    evaluations: int
    generations: int
    history: list = field(default_factory=list)   # best cost per generation

    def as_dict(self) -> dict:
        return {'config': asdict(self.config), 'cost': self.cost, 'measured': asdict(self.measured),
                'evaluations': self.evaluations, 'generations': self.generations}


def default_duration(target: CpgTarget) -> float:
    """Simulated time per candidate: room for a transient of up to 12 s or 6 periods, then 8 cycles."""
    return max(12.0, 6.0 * target.period) + 8.0 * target.period


def measure(configs, target: CpgTarget, duration: float, dt: float = 1e-3, init=None, record_every: int = 5):
    """Integrate ``configs`` as one batch from ``init`` ((u, v); default the paper-like state) and
    measure each: [Measured], plus (t, H)."""
    batch = BatchCpg(configs, target.gait)
    batch.set_state(*(paper_like_state() if init is None else init))
    t, h = batch.simulate(duration, dt, record_every)
    return [Measured.of(t, h[i]) for i in range(len(configs))], (t, h)


def measure_chunk(job) -> list:
    """[Measured] of one chunk of a generation: ``(configs, target, duration, dt, init, record_every)``
    (module level, so that a worker process or a Ray worker can run it)."""
    configs, target, duration, dt, init, record_every = job
    return measure(configs, target, duration, dt, init, record_every)[0]


def evaluate(configs, target, weights, duration, dt, init=None, record_every=5, executor=None):
    """Costs of a list of (CpgConfig, violation) pairs; the feasible ones integrated as one batch, or
    with an ``executor`` (kamanbare_tuning.execution) as one batch per worker."""
    from .execution import Failed
    costs = np.empty(len(configs))
    feasible = [i for i, (_c, viol) in enumerate(configs) if viol <= 0.0]
    for i, (_c, viol) in enumerate(configs):
        if viol > 0.0:
            costs[i] = INFEASIBLE * (1.0 + viol)
    if not feasible:
        return costs
    cfgs = [configs[i][0] for i in feasible]
    workers = getattr(executor, 'jobs', None) or getattr(executor, 'workers', 1)
    if executor is None or workers <= 1 or len(cfgs) < 2:
        ms = measure_chunk((cfgs, target, duration, dt, init, record_every))
    else:
        chunks = np.array_split(np.arange(len(cfgs)), min(workers, len(cfgs)))
        jobs = [([cfgs[j] for j in c], target, duration, dt, init, record_every) for c in chunks]
        ms = []
        for part in executor.map(measure_chunk, jobs, progress=False):
            if isinstance(part, Failed):
                raise RuntimeError(f'a worker failed: {part.error}')
            ms.extend(part)
    for i, m in zip(feasible, ms):
        costs[i] = cost(m, target, weights, duration)
    return costs


def refine_period(cfg: CpgConfig, measured_period: float, target_period: float) -> CpgConfig:
    tr, ta = theory.scale_for_period(cfg.tr, cfg.ta, measured_period, target_period)
    return cfg.with_(tr=tr, ta=ta)


def tune(target: CpgTarget, start: CpgConfig | None = None, free=PARAM_NAMES, max_evals: int = 400,
         popsize: int = 16, sigma0: float = 0.15, seed: int = 1, dt: float = 2e-3, final_dt: float = 1e-3,
         duration: float | None = None, weights: Weights | None = None, init=None, log=None,
         executor=None) -> TuneResult:
    """CMA-ES (the ``cma`` package) over the free parameters; see the module docstring. With an
    ``executor`` (kamanbare_tuning.execution) each generation is split into one batch per worker."""
    import cma
    target.validate()
    weights = weights or Weights()
    start = start or PRESETS['paper-tuned']
    start.validate()
    if max_evals < popsize:
        raise ValueError(f'max_evals ({max_evals}) must be at least one generation (popsize {popsize})')
    enc = Encoding(start, free)
    duration = duration or default_duration(target)
    x0 = enc.encode(start)
    if len(enc.free) == 1:              # cma needs two dimensions: search one parameter by a scan instead
        return _scan(enc, target, weights, duration, dt, final_dt, init, max_evals)
    es = cma.CMAEvolutionStrategy(x0, sigma0, {'bounds': [0.0, 1.0], 'popsize': popsize, 'seed': seed,
                                               'maxfevals': max_evals, 'verbose': -9})
    history = []
    best_x, best_cost = x0, math.inf
    evals = 0
    while not es.stop() and evals + popsize <= max_evals:
        xs = es.ask()
        costs = evaluate([enc.decode(x) for x in xs], target, weights, duration, dt, init, executor=executor)
        es.tell(xs, costs.tolist())
        evals += len(xs)
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best_cost, best_x = float(costs[i]), np.array(xs[i])
        history.append(best_cost)
        if log:
            log(f'generation {len(history):3d}: {evals:4d} evaluations, best cost {best_cost:.4g}')
    return _finish(enc.decode(best_x)[0], target, weights, duration, final_dt, init, evals, len(history), history)


def _scan(enc, target, weights, duration, dt, final_dt, init, max_evals):
    xs = np.linspace(0.0, 1.0, max(2, max_evals))[:, None]
    costs = evaluate([enc.decode(x) for x in xs], target, weights, duration, dt, init)
    best = xs[int(np.argmin(costs))]
    return _finish(enc.decode(best)[0], target, weights, duration, final_dt, init, len(xs), 1, [float(costs.min())])


def _finish(cfg, target, weights, duration, dt, init, evals, gens, history):
    m = measure([cfg], target, duration, dt, init)[0][0]
    if m.oscillating and m.period > 0:
        # the period exactly (time scaling), then the amplitude (on the limit cycle it scales with u0;
        # from a fixed start the transient may change, so each step is kept only if the cost drops)
        for refine in (lambda c, mm: refine_period(c, mm.period, target.period),
                       lambda c, mm: c.with_(u0=c.u0 * target.amplitude / float(np.mean(mm.amplitude)))):
            refined = refine(cfg, m)
            m2 = measure([refined], target, duration, dt, init)[0][0]
            if cost(m2, target, weights, duration) <= cost(m, target, weights, duration) and inside(refined):
                cfg, m = refined, m2
    return TuneResult(cfg, cost(m, target, weights, duration), m, evals, gens, history)


def parse_lags(text: str) -> tuple:
    """'walk' (a gait name) or four comma-separated numbers, in cycles behind LEG1."""
    if text in GAITS:
        return tuple(GAITS[text])
    try:
        lags = tuple(float(x) for x in text.split(','))
    except ValueError:
        raise ValueError(f'phase lags must be a gait name ({", ".join(GAITS)}) or 4 numbers, got {text!r}') from None
    if len(lags) != 4:
        raise ValueError(f'phase lags need 4 numbers (LEG1..LEG4), got {len(lags)}')
    return lags
