"""`swarmlink train controller` argument errors are clear and exit 2 without training."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.cli import main


@pytest.mark.parametrize("args,message", [
    (["--fleets", "quad:2,blimp:1"], "bad fleet 'blimp:1'"),
    (["--steps", "0"], "must be positive"),
    (["--time-limit-min", "-1"], "must be positive"),
])
def test_bad_arguments_exit_2(args: list[str], message: str, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "controller", *args, "--out", str(tmp_path / "run")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_export_without_checkpoint_is_an_error(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "controller", "--export", str(tmp_path)]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_resume_without_a_run_is_an_error(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "controller", "--resume", str(tmp_path / "none")]) == 2
    assert "config.json" in capsys.readouterr().err
