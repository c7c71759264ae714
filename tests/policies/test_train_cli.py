"""`swarmlink train controller` argument errors are clear and exit 2 without training."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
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


def test_sigint_stops_a_background_training_and_keeps_a_checkpoint(tmp_path: Path) -> None:
    """Started as a background job is (SIGINT ignored), Ctrl-C still stops training cleanly."""
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "server", "train", "controller", "--no-eval", "--steps",
           "10000000", "--fleets", "quad:2", "--eval-every", "100000000", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    log = run / "train.log"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if log.is_file() and "stops training" in log.read_text():
            break
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.fail(f"training did not start: {proc.communicate()[0]}")
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("training ignored SIGINT")
    assert proc.returncode == 130, out
    assert "stopped by SIGINT" in out
    assert (run / "checkpoints" / "latest.zip").is_file()
    meta = json.loads((run / "policy" / "ppo_swarm.json").read_text())
    assert meta["stopped_by_signal"] == "SIGINT" and meta["steps"] < 10_000_000
