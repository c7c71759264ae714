"""How fast ``gmp_drl+lns`` reaches ``lns``'s quality: both at several time limits.

Usage: ``python benchmarks/allocation/time_to_quality.py [SCALE] [SEEDS]`` (default large, 5).
Prints, per method and time limit, the mean tasks done and mean ``S = U + alpha + beta``
over the paper scenario's seeds, and each seed's ``S``; writes ``time_to_quality.json``
beside this file. Wall-clock limits: run it on a quiet, pinned core.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

from missions.allocators import allocate
from missions.evaluate import Problem
from missions.scenarios import paper_scenario

LIMITS_S = (0.5, 1.0, 2.0, 5.0)
METHODS = ("lns", "gmp_drl+lns")


def main(scale: str = "large", seeds: int = 5) -> None:
    """Run every method at every limit on every seed; print and save the table."""
    allocate(paper_scenario(scale, 0), "gmp_drl")  # load torch and the weights once
    rows = []
    for method in METHODS:
        for limit in LIMITS_S:
            done, scores, calls = [], [], []
            for seed in range(seeds):
                mission = paper_scenario(scale, seed)
                problem = Problem(mission)
                started = time.perf_counter()
                plan = allocate(mission, method, seed=0, time_limit_s=limit)
                calls.append(time.perf_counter() - started)
                e = problem.evaluate(problem.from_assignment(plan.assignment()))
                assert e is not None
                done.append(e.n_done)
                scores.append(problem.score(e))
            rows.append({"method": method, "limit_s": limit, "done": done, "score": scores,
                         "call_s": calls})
            print(f"{method:12s} {limit:4.1f} s: done {statistics.fmean(done):5.1f}, "
                  f"S {statistics.fmean(scores):.4f}, call {max(calls):.2f} s at most; per seed "
                  + " ".join(f"{s:.4f}" for s in scores), flush=True)
    out = Path(__file__).with_name("time_to_quality.json")
    out.write_text(json.dumps({"scale": scale, "seeds": seeds, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "large",
         int(sys.argv[2]) if len(sys.argv) > 2 else 5)
