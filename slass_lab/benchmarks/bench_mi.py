"""Time and peak memory of one ``mutual_information_and_gradient`` call (eq. 10-11).

Run as ``python -m slass_lab.benchmarks.bench_mi`` (from the repository root). For K = 1, 2, 3 at the
paper's particle counts (M_r, M_s) = (30, 30), (100, 100), (300, 300) it prints, per
realistic belief, the best and median wall time of one ``mutual_information_and_gradient``
call (which builds the sample design), the median of one evaluation of a prepared
:class:`~policies.mi.objective.MutualInformationObjective` (what the controller's
ascent pays per step) by the numba kernel and by the numpy reference, all measured in
turn in one run, and the call's peak traced memory (tracemalloc). Beliefs:

* ``broad``: the initial belief, source particles uniform on [0, 150]^2, robot particles
  at the start formation (jittered by 1 m);
* ``concentrated-resampled``: a blob of std 3 m at the source (100, 100), robot
  particles copied with their source sets from M_r/5 ancestors and source particles
  from M_s/3 (exact duplicates, as after resampling);
* ``multimodal-near``: three blobs of std 4 m, robots 5-7 m from the main one;
* ``rbpf``: the paper's RBPF after 15 cycles of the true system, if ``slass_env`` is
  importable.

Monte Carlo options (:data:`policies.mi.objective.DEFAULT_MC_OPTIONS`) can be passed as
``key=value`` arguments, e.g.
``python -m slass_lab.benchmarks.bench_mi n_robot=16 n_outer=24``.
"""

from __future__ import annotations

import sys
import time
import tracemalloc
from typing import Any

import numpy as np

from policies.mi.objective import (
    DEFAULT_MC_OPTIONS,
    MutualInformationObjective,
    mutual_information_and_gradient,
)
from slass_env import RBPF, SLASSConfig
from slass_env.model import measure, motion_step, unit_controls

PAPER_COUNTS = {1: (30, 30), 2: (100, 100), 3: (300, 300)}
STARTS = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
NEAR = np.array([[95.0, 97.0], [104.0, 95.0], [99.0, 106.0]])
MODES = np.array([[100.0, 100.0], [60.0, 120.0], [120.0, 50.0]])


Belief = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def synthetic(kind: str, k: int, m_r: int, m_s: int, seed: int = 0) -> Belief:
    rng = np.random.default_rng(seed)
    if kind == "broad":
        x = STARTS[None, :k] + rng.standard_normal((m_r, k, 2))
        s = rng.uniform(0.0, 150.0, (m_r, m_s, 2))
        return x, np.ones(m_r), s, np.ones((m_r, m_s))
    if kind == "concentrated-resampled":
        x = STARTS[None, :k] + 20.0 + rng.standard_normal((m_r, k, 2))
        s = MODES[0] + 3.0 * rng.standard_normal((m_r, m_s, 2))
        anc = np.sort(rng.integers(0, max(1, m_r // 5), m_r))
        src = np.sort(rng.integers(0, max(1, m_s // 3), (m_r, m_s)), axis=1)
        s = np.take_along_axis(s[anc], src[..., None], axis=1)
        return x[anc], np.ones(m_r), s, np.ones((m_r, m_s))
    if kind == "multimodal-near":
        x = NEAR[None, :k] + rng.standard_normal((m_r, k, 2))
        s = MODES[rng.integers(0, 3, (m_r, m_s))] + 4.0 * rng.standard_normal((m_r, m_s, 2))
        return x, rng.uniform(0.5, 1.5, m_r), s, rng.uniform(0.5, 1.5, (m_r, m_s))
    raise ValueError(kind)


def rbpf_belief(k: int, cycles: int = 15, seed: int = 0) -> Belief:
    """The paper's RBPF after ``cycles`` cycles of robots moving toward the source."""
    cfg = SLASSConfig.paper(num_robots=k)
    rng = np.random.default_rng(seed)
    belief = RBPF(cfg, seed)
    robots = np.array(cfg.starts_array, dtype=float)
    source = np.array([100.0, 100.0])
    for _ in range(cycles):
        c = unit_controls(source[None] - robots, cfg.step_length)
        robots = motion_step(robots[None], c, cfg.sigma_c2, rng)[0]
        belief.predict(c)
        z_src, z_rr = measure(robots, source, cfg.range_model, rng)
        belief.update(z_src, z_rr if k > 1 else None)
    x, w, s, ws = belief.source_hypotheses()
    return np.array(x), np.array(w), np.array(s), np.array(ws)


def bench(belief: Belief, options: dict[str, Any], repeats: int = 15) -> tuple[float, float, float, float, float, int]:
    """(value, best call, median call, median prepared numba, median prepared numpy [s], peak call [bytes])."""
    x, w, s, ws = belief
    prepared = {b: MutualInformationObjective(w, s, ws, backend=b, **options) for b in ("numba", "numpy")}
    mutual_information_and_gradient(*belief, **options)  # warm-up (tables of draws, numba cache, imports)
    for objective in prepared.values():
        objective.value_and_gradient(x)
    calls: list[float] = []
    evals: dict[str, list[float]] = {b: [] for b in prepared}
    for _ in range(repeats):
        t0 = time.perf_counter()
        value, _ = mutual_information_and_gradient(*belief, **options)
        calls.append(time.perf_counter() - t0)
        for b, objective in prepared.items():
            t0 = time.perf_counter()
            objective.value_and_gradient(x)
            evals[b].append(time.perf_counter() - t0)
    tracemalloc.start()
    try:
        mutual_information_and_gradient(*belief, **options)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return value, np.min(calls), np.median(calls), np.median(evals["numba"]), np.median(evals["numpy"]), peak


def main(argv: list[str] | None = None) -> int:
    """``--quick``: fewer repetitions; ``key=value``: Monte Carlo options."""
    argv = sys.argv[1:] if argv is None else list(argv)
    repeats = 5 if "--quick" in argv else 15
    options: dict = {}
    for arg in (a for a in argv if a != "--quick"):
        if "=" not in arg:
            raise SystemExit(f"usage: python -m slass_lab.benchmarks.bench_mi [--quick] [key=value ...]; got {arg!r}")
        key, _, val = arg.partition("=")
        options[key] = type(DEFAULT_MC_OPTIONS.get(key, 0))(val) if key != "merge_duplicates" else val == "True"
    print(f"Monte Carlo options: {dict(DEFAULT_MC_OPTIONS, **options)}")
    head = f"{'K':>2} {'(M_r, M_s)':>11} {'belief':<24} {'MI [nats]':>9} {'call best':>9} {'median':>7}"
    print(f"{head} {'prepared numba':>14} {'numpy':>7} {'peak [MB]':>9}   (times in ms)")
    for k, (m_r, m_s) in PAPER_COUNTS.items():
        beliefs = {
            kind: synthetic(kind, k, m_r, m_s) for kind in ("broad", "concentrated-resampled", "multimodal-near")
        }
        beliefs["rbpf"] = rbpf_belief(k)
        for name, belief in beliefs.items():
            value, best, median, numba, numpy_, peak = bench(belief, options, repeats)
            row = f"{k:>2} {str((m_r, m_s)):>11} {name:<24} {value:9.4f} {best * 1e3:9.2f} {median * 1e3:7.2f}"
            print(f"{row} {numba * 1e3:14.2f} {numpy_ * 1e3:7.2f} {peak / 1e6:9.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
