"""Score a learned allocator's weights as the allocator serves them (decoded), per paper scale.

Usage: ``python benchmarks/allocation/decoded_score.py METHOD WEIGHTS_DIR`` prints, per
scale, the mean ``S = U + alpha + beta`` of the decoded plans over benchmark seeds 0-4, the
tasks left undone and each seed's ``S``. Used to compare training lengths
(``training_length.md``).
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import torch

from missions.allocators.dqn import load_network
from missions.allocators.inference import decode
from missions.evaluate import Problem
from missions.scenarios import paper_scenario


def main(method: str, weights: Path) -> None:
    """Print the decoded plans' scores of ``weights/<method>.pt``."""
    torch.set_num_threads(1)
    net = load_network(weights / f"{method}.pt")
    for scale in ("small", "medium", "large"):
        scores, undone = [], 0
        for seed in range(5):
            problem = Problem(paper_scenario(scale, seed))
            routes, left, _ = decode(net, problem)
            e = problem.evaluate(routes)
            assert e is not None
            scores.append(problem.score(e))
            undone += len(left)
        print(f"{method} {weights} {scale}: S mean {statistics.fmean(scores):.4f}, "
              f"undone {undone}, per seed " + " ".join(f"{x:.3f}" for x in scores), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]))
