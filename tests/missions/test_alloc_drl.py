"""The shipped learned allocators, and `train allocator` reproducing a model."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from missions import cli_commands
from missions.allocators import allocate, allocator_names
from missions.allocators.drl import TRAINED
from missions.checker import check
from missions.scenarios import paper_scenario, sized_scenario


@pytest.mark.parametrize("method", ["gmp_drl", "drl"])
def test_shipped_weights_have_their_metadata(method: str) -> None:
    meta = json.loads((TRAINED / f"{method}.json").read_text())
    assert meta["method"] == method
    assert meta["command"].startswith("swarmlink train allocator")
    assert f"--method {method}" in meta["command"]
    assert meta["episodes_done"] == meta["config"]["episodes"]
    assert meta["config"]["priors"] == (method == "gmp_drl")
    assert set(meta["figures"]["holdout"]) == set(meta["scales"])


@pytest.mark.parametrize("method", ["gmp_drl", "drl"])
@pytest.mark.parametrize("vehicles", [3, 10, 25])
def test_shipped_weights_plan_any_fleet_checker_valid(method: str, vehicles: int) -> None:
    assert method in allocator_names()
    mission = sized_scenario(vehicles, vehicles, seed=7)
    plan = allocate(mission, method, seed=0)
    violations, done = check(mission, plan)
    assert all(v.constraint == "unassigned" for v in violations)
    assert plan.metrics["constraints_ok"]
    assert plan.metrics["tasks_done"] == len(done) > 0
    assert set(plan.undone) == {s.id for s in mission.task_specs()} - done
    assert plan.info["model"] == method


def test_learned_plan_is_the_same_for_any_seed() -> None:
    mission = paper_scenario("medium", 3)
    a = allocate(mission, "gmp_drl", seed=0).assignment()
    assert allocate(mission, "gmp_drl", seed=9).assignment() == a


def test_train_allocator_command_writes_loadable_weights(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli_commands.main(["train", "allocator", "--method", "gmp_drl", "--episodes", "3",
                              "--scales", "small", "--instances", "1", "--out", str(tmp_path)])
    assert code == 0
    meta = json.loads((tmp_path / "gmp_drl.json").read_text())
    assert meta["episodes_done"] == 3 and len(meta["history"]["reward"]) == 3
    assert "--episodes 3" in meta["command"] and "--scales small" in meta["command"]
    assert json.loads(capsys.readouterr().out)["method"] == "gmp_drl"
    monkeypatch.setenv("SWARMLINK_ALLOCATOR_WEIGHTS", str(tmp_path))
    mission = paper_scenario("small", 2)
    plan = allocate(mission, "gmp_drl")
    assert plan.metrics["constraints_ok"]


def test_cli_defaults_match_the_training_module() -> None:
    from missions.training import FIRST_SEED, METHODS

    assert set(cli_commands.LEARNED) == set(METHODS)
    assert cli_commands.TRAIN_FIRST_SEED == FIRST_SEED


def test_train_allocator_refuses_bad_episodes(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_commands.main(["train", "allocator", "--episodes", "0"]) == 2
    assert "episodes" in capsys.readouterr().err
