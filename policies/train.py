"""Training of the PPO swarm controller with stable-baselines3.

`train` builds one `VehicleVecEnv` over a mix of fleets (sizes and
airframes), wraps it in VecNormalize (observations and rewards), and runs
PPO with the issue's defaults. A run directory holds everything: the
TensorBoard logs, ``train.log``, ``eval.jsonl`` (task metrics of the current
policy against the guidance law on fixed scenarios), checkpoints every
``checkpoint_every`` steps (``checkpoints/latest.zip`` + ``latest_vecnorm.pkl``
+ ``latest.json``), and at the end the exported policy (``policy/ppo_swarm``).
A run stopped for any reason resumes from its latest checkpoint with
``--resume RUN_DIR``. The wall-clock budget (``--time-limit-min``) is honoured
by stopping at the next step and exporting what was learned so far.
"""

from __future__ import annotations

import contextlib
import json
import logging
import pickle
import shlex
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize
from tqdm import tqdm

from policies.env import EnvConfig, SwarmEnv, VehicleVecEnv
from policies.guidance import GuidanceController
from policies.observation import ActionSpec, ObservationSpec
from policies.pool import SMALL_BOUND
from policies.ppo import (
    DEFAULT_POLICY,
    NET_ARCH,
    ActorPolicy,
    PolicyFileError,
    PPOController,
    actor_network,
    load_policy,
)
from policies.rewards import RewardConfig
from policies.runner import EpisodeResult, run_episode, summarise
from policies.scenarios import Scenario, antipodal_scenario, pool_scenario, scaled_bounds
from policies.sim import SimConfig

log = logging.getLogger(__name__)

DEFAULT_FLEETS = "quad:2,quad:4,quad:6,quad:10,nano:4,nano:8"


@dataclass
class TrainConfig:
    """Every knob of a training run (the issue's PPO defaults)."""

    total_steps: int = 3_000_000
    """Vehicle-steps (one per vehicle per control tick) to train for."""
    seed: int = 0
    fleets: str = DEFAULT_FLEETS
    """Comma-separated AIRFRAME:VEHICLES, one simulated fleet each."""
    neighbours: int = 6
    autopilot_hz: float = 120.0
    episode_len_sec: float = 40.0
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.10
    n_steps: int = 512
    batch_size: int = 128
    n_epochs: int = 5
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -0.8
    checkpoint_every: int = 100_000
    eval_every: int = 200_000
    time_limit_min: float | None = None
    bc_steps: int = 0
    """Vehicle-steps of ORCA demonstrations to behaviour-clone the actor from before PPO
    (0: none). The demonstrations are flown with the teacher's action plus noise."""
    bc_epochs: int = 8
    bc_noise: float = 0.3
    near_miss_penalty: float = -1.0
    """Reward per neighbour inside the near-miss distance, per step (`RewardConfig.near_miss`)."""
    critic_warmup_rollouts: int = 0
    """After cloning, this many rollouts train only the critic (the actor is frozen)."""
    action_base: str = "guidance"
    """What the learned correction is added to (`ActionSpec.base`): ``guidance``, or
    ``orca`` so that the untrained policy (mean action near zero) already flies ORCA."""
    shield: bool = False
    """Pass the policy's set-points through ORCA (`ActionSpec.shield`), in training as in flight."""
    gate: float = 0.0
    """Traffic gate of the correction, in near-miss distances (`ActionSpec.gate`; 0: off)."""
    handback: float = 0.0
    """Hand-back distance of the correction, in near-miss distances (`ActionSpec.handback`;
    0: off)."""
    init_policy: str | None = None
    """A policy file (``NAME.pt`` + ``NAME.json``, e.g. the shipped one) whose actor and
    normalisation statistics this run starts from; the critic starts fresh (pair it with
    ``critic_warmup_rollouts``)."""
    init_from: str | None = None
    """A run directory whose latest checkpoint (weights and normalisation) this run starts
    from instead of a fresh network: fine-tuning under another configuration."""
    threads: int = 1
    """torch threads: one, since more threads thrash on a shared 2-core machine."""
    safety_filter: bool = False
    """Fly every training step behind the safety filter (`policies.safety`), as the server
    does; the periodic evaluations then fly every controller behind it too."""
    density_curriculum: float = 0.0
    """Share of the run over which traffic density rises from sparse to the layouts' own
    (`policies.env.draw_layout`; 0: full density from the start)."""
    net_arch: list[int] = field(default_factory=lambda: list(NET_ARCH))


def parse_fleets(text: str) -> list[tuple[str, int]]:
    """``"quad:6,nano:4"`` -> [("quad", 6), ("nano", 4)]; raises ValueError naming the bad part."""
    out = []
    for part in text.split(","):
        model, sep, count = part.strip().partition(":")
        if not sep or model not in ("quad", "nano") or not count.isdigit() or int(count) < 1:
            raise ValueError(f"bad fleet {part!r}: expected AIRFRAME:VEHICLES with AIRFRAME "
                             "quad or nano and VEHICLES >= 1")
        out.append((model, int(count)))
    return out


def action_spec(cfg: TrainConfig) -> ActionSpec:
    """How the run's actions become set-points."""
    return ActionSpec(base=cfg.action_base, shield=cfg.shield, gate=cfg.gate,
                      handback=cfg.handback)


def make_vec_env(cfg: TrainConfig) -> VehicleVecEnv:
    envs = []
    for k, (model, n) in enumerate(parse_fleets(cfg.fleets)):
        env_cfg = EnvConfig(
            n_vehicles=n, sim=SimConfig(model=model, autopilot_hz=cfg.autopilot_hz),
            reward=RewardConfig(near_miss=cfg.near_miss_penalty),
            observation=ObservationSpec(neighbours=cfg.neighbours),
            episode_len_sec=cfg.episode_len_sec,
            action=action_spec(cfg),
            safety_filter=cfg.safety_filter,
        )
        envs.append(SwarmEnv(env_cfg, seed=cfg.seed * 1000 + k))
    return VehicleVecEnv(envs)


def eval_scenarios() -> list[tuple[str, Scenario]]:
    """Fixed checks during training: crossing traffic and pools, both airframes.

    The 20-quad swap and the dense pool are where a learned correction most
    often trades separation for time (benchmarks/controller), so they are here.
    """
    return [
        ("quad", antipodal_scenario(6, max_speed_mps=5.0, seed=1)),
        ("quad", antipodal_scenario(20, max_speed_mps=5.0, seed=3)),
        ("quad", pool_scenario(6, 60, SMALL_BOUND, seed=13, max_speed_mps=5.0,
                               spacing_m=3.75)),
        ("quad", pool_scenario(6, 20, scaled_bounds(SMALL_BOUND, 3.0), seed=11,
                               max_speed_mps=4.0, spacing_m=3.0)),
        ("nano", antipodal_scenario(6, radius_m=2.5, spacing_m=0.8, max_speed_mps=1.5,
                                    seed=2)),
        ("nano", pool_scenario(6, 20, SMALL_BOUND, seed=12, max_speed_mps=2.0,
                               spacing_m=0.8)),
    ]


def evaluate_policy(policy: ActorPolicy | str | None, autopilot_hz: float = 240.0,
                    seed: int = 0, safety_filter: bool = False) -> dict[str, dict[str, float]]:
    """Task metrics on `eval_scenarios` for ``policy``, or the classical controller of
    that name (None: the guidance law).

    Flown at the SITL's own autopilot rate (240 Hz), whatever the training rate.
    """
    from policies import make_controller

    results: list[EpisodeResult] = []
    for model, scenario in eval_scenarios():
        sim = SimConfig(model=model, autopilot_hz=autopilot_hz)
        near = sim.near_miss_distance_m
        controller = (GuidanceController() if policy is None
                      else make_controller(policy, near) if isinstance(policy, str)
                      else PPOController(policy, near_miss_m=near))
        if safety_filter:
            from policies.safety import filtered

            controller = filtered(controller, near)
        results.append(run_episode(controller, scenario, sim, max_time_s=90.0, seed=seed))
    out = {f"{m}/{r.scenario}": summarise([r]) for (m, _), r in
           zip(eval_scenarios(), results, strict=True)}
    out["all"] = summarise(results)
    return out


def export_policy(model: PPO, vecnorm: VecNormalize, cfg: TrainConfig) -> ActorPolicy:
    """The deterministic actor of ``model`` with the normalisation statistics of ``vecnorm``."""
    spec = ObservationSpec(neighbours=cfg.neighbours)
    net = actor_network(spec.size, tuple(cfg.net_arch))
    linears = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    mine = [m for m in net if isinstance(m, torch.nn.Linear)]
    for dst, src in zip(mine, [*linears, model.policy.action_net], strict=True):
        dst.load_state_dict(src.state_dict())
    rms = vecnorm.obs_rms
    return ActorPolicy(net, spec, action_spec(cfg), np.asarray(rms.mean),
                       np.asarray(rms.var), vecnorm.clip_obs, vecnorm.epsilon)


def teacher_actions(env: SwarmEnv, teacher: Any) -> np.ndarray:
    """(N, 3) normalised actions that make ``env``'s set-points equal the ``teacher``'s."""
    obs = env._fleet_obs
    spec = env.config.action
    corr = teacher.setpoints(obs) - spec.base_velocity(obs, env.near_miss_m)
    scale = np.stack([spec.horizontal_fraction * obs.max_speed_mps] * 2
                     + [np.full(len(obs), spec.vertical_mps)], axis=1)
    return np.clip(corr / scale, -1.0, 1.0)


def behaviour_clone(model: PPO, env: VecNormalize, cfg: TrainConfig) -> dict[str, float]:
    """Fit the actor's mean to ORCA's corrections on states the teacher (plus noise) visits.

    Gives PPO a start that already keeps vehicles apart; the observation
    statistics of VecNormalize are updated from the same states.
    """
    from policies import make_controller

    venv = env.venv
    assert isinstance(venv, VehicleVecEnv)
    teachers = [make_controller("orca", e.near_miss_m) for e in venv.envs]
    rng = np.random.default_rng(cfg.seed + 7)
    xs, ys = [], []
    obs = venv.reset()
    ticks = max(1, cfg.bc_steps // venv.num_envs)
    for _ in tqdm(range(ticks), desc="demonstrations", unit="tick", file=sys.stderr,
                  mininterval=5.0):
        target = np.concatenate([teacher_actions(e, t) for e, t in
                                 zip(venv.envs, teachers, strict=True)])
        xs.append(obs.copy())
        ys.append(target)
        env.obs_rms.update(obs)
        noisy = np.clip(target + rng.normal(0.0, cfg.bc_noise, target.shape), -1.0, 1.0)
        obs, _, _, _ = venv.step(noisy.astype(np.float32))
    x_raw, y = np.concatenate(xs), np.concatenate(ys).astype(np.float32)
    x = env.normalize_obs(x_raw).astype(np.float32)
    policy = model.policy
    actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    opt = torch.optim.Adam(actor, lr=1e-3)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)
    with torch.no_grad():
        first = float(torch.nn.functional.mse_loss(
            policy.action_net(policy.mlp_extractor.forward_actor(xt)), yt))
    losses = []
    for _ in range(cfg.bc_epochs):
        perm = torch.randperm(len(xt))
        for k in range(0, len(xt), 256):
            idx = perm[k:k + 256]
            mean = policy.action_net(policy.mlp_extractor.forward_actor(xt[idx]))
            loss = torch.nn.functional.mse_loss(mean, yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
        log.info("behaviour cloning epoch: mse %.4f over %d samples", np.mean(losses[-50:]),
                 len(xt))
    return {"samples": len(xt), "initial_mse": first, "final_mse": float(np.mean(losses[-50:]))}


class DensityCurriculum(BaseCallback):
    """Raises every training fleet's traffic density from sparse to full over the first
    ``share`` of the run (`policies.env.draw_layout`)."""

    def __init__(self, envs: list[SwarmEnv], total_steps: int, share: float) -> None:
        super().__init__()
        self.envs, self.total, self.share = envs, total_steps, share

    def _on_rollout_start(self) -> None:
        density = min(1.0, 0.25 + 0.75 * self.num_timesteps / (self.share * self.total))
        for env in self.envs:
            env.density = density

    def _on_step(self) -> bool:
        return True


class CriticWarmup(BaseCallback):
    """Freezes the actor (weights and log-std) for the first rollouts after cloning."""

    def __init__(self, rollouts: int) -> None:
        super().__init__()
        self.left = rollouts

    def _actor(self) -> list[torch.nn.Parameter]:
        p = self.model.policy
        return [*p.mlp_extractor.policy_net.parameters(), *p.action_net.parameters(),
                p.log_std]

    def _on_training_start(self) -> None:
        if self.left > 0:
            for param in self._actor():
                param.requires_grad_(False)

    def _on_rollout_end(self) -> None:
        # Called before the update on this rollout, which must still be critic-only.
        self.left -= 1

    def _on_rollout_start(self) -> None:
        if self.left == 0:
            self.left = -1
            for param in self._actor():
                param.requires_grad_(True)
            log.info("critic warm-up over: the actor trains from now on")

    def _on_step(self) -> bool:
        return True


class TrainingMonitor(BaseCallback):
    """Progress bar, episode task metrics, checkpoints, periodic evaluation, wall budget."""

    def __init__(self, run_dir: Path, cfg: TrainConfig, start_steps: int,
                 prior_wall_s: float = 0.0) -> None:
        super().__init__()
        self.prior_wall_s = prior_wall_s
        self.run_dir, self.cfg = run_dir, cfg
        self.started = time.monotonic()
        self.deadline = (None if cfg.time_limit_min is None
                         else self.started + 60.0 * cfg.time_limit_min)
        self.next_checkpoint = start_steps + cfg.checkpoint_every
        self.next_eval = start_steps + cfg.eval_every
        self.bar = tqdm(total=cfg.total_steps, initial=start_steps, unit="step",
                        desc="ppo", file=sys.stderr, mininterval=5.0, smoothing=0.05)
        self.fleet_episodes: list[dict[str, Any]] = []
        self.stopped_by_budget = False
        self.stop_signal: int | None = None
        """Set by a signal handler: training stops at the next step, keeping what it has."""
        self.best_score: tuple[float, ...] | None = None

    def _on_step(self) -> bool:
        steps = self.num_timesteps
        self.bar.update(steps - self.bar.n)
        for info in self.locals.get("infos", []):
            if "fleet_episode" in info:
                self.fleet_episodes.append(info["fleet_episode"])
        if steps >= self.next_checkpoint:
            self.next_checkpoint += self.cfg.checkpoint_every
            save_checkpoint(self.model, self.run_dir, steps,
                            self.prior_wall_s + time.monotonic() - self.started)
        if steps >= self.next_eval:
            self.next_eval += self.cfg.eval_every
            self.evaluate(steps)
        if self.stop_signal is not None:
            log.info("%s received at %d steps: saving and stopping",
                     signal.Signals(self.stop_signal).name, steps)
            return False
        if self.deadline is not None and time.monotonic() > self.deadline:
            log.info("wall-clock budget of %.1f min reached at %d steps",
                     self.cfg.time_limit_min, steps)
            self.stopped_by_budget = True
            return False
        return True

    def _on_rollout_end(self) -> None:
        eps, self.fleet_episodes = self.fleet_episodes, []
        if not eps:
            return
        done = np.mean([e["exhausted"] for e in eps])
        coll = np.mean([e["collided"] for e in eps])
        near = np.mean([e["near_misses"] for e in eps])
        self.logger.record("task/pool_done_share", float(done))
        self.logger.record("task/collision_share", float(coll))
        self.logger.record("task/near_misses_per_episode", float(near))
        log.info("steps %d: %d fleet episodes, pool done %.0f%%, collisions %.0f%%, "
                 "near-misses %.2f per episode", self.num_timesteps, len(eps), 100 * done,
                 100 * coll, near)

    def evaluate(self, steps: int, model: PPO | None = None) -> dict[str, Any]:
        """Task metrics of the current policy; ``model`` before learning has started."""
        in_training = model is None
        model = model or self.model
        assert isinstance(model, PPO)
        vecnorm = model.get_env()
        assert isinstance(vecnorm, VecNormalize)
        figures = evaluate_policy(export_policy(model, vecnorm, self.cfg),
                                  safety_filter=self.cfg.safety_filter)
        total = figures["all"]
        if in_training:
            for key in ("completion", "near_misses", "collisions", "mission_time_s"):
                self.logger.record(f"eval/{key}", total[key])
        record = {"steps": steps, "wall_s": time.monotonic() - self.started, **figures}
        with (self.run_dir / "eval.jsonl").open("a") as f:
            f.write(json.dumps(record) + "\n")
        score = (round(total["completion"], 3), -total["collisions"], -total["near_misses"],
                 -total["mission_time_s"])
        if self.best_score is None or score > self.best_score:
            self.best_score = score
            export_policy(model, vecnorm, self.cfg).save(
                self.run_dir / "best" / "ppo_swarm",
                {"steps": steps, "seed": self.cfg.seed, "evaluation": {"ppo": figures},
                 "config": asdict(self.cfg), "note": "best periodic evaluation so far"})
            log.info("best evaluation so far at %d steps: exported to %s", steps,
                     self.run_dir / "best")
        log.info("eval at %d steps: completion %.2f, near-misses %.1f, collisions %d, "
                 "time %.1f s", steps, total["completion"], total["near_misses"],
                 int(total["collisions"]), total["mission_time_s"])
        return record

    def _on_training_end(self) -> None:
        self.bar.close()


@contextlib.contextmanager
def stop_on_signals(monitor: TrainingMonitor) -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP stop training cleanly at the next step, whatever
    disposition the process inherited (a background job starts with SIGINT ignored)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def request_stop(signum: int, _frame: object) -> None:
        monitor.stop_signal = signum

    previous = {sig: signal.signal(sig, request_stop) for sig in STOP_SIGNALS}
    log.info("Ctrl-C, SIGTERM or SIGHUP stops training at the next step and keeps a checkpoint")
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def save_checkpoint(model: PPO, run_dir: Path, steps: int,
                    wall_s: float | None = None) -> None:
    """Write ``checkpoints/latest.*`` atomically enough: files first, the pointer last."""
    ck = run_dir / "checkpoints"
    ck.mkdir(parents=True, exist_ok=True)
    model.save(ck / "latest_tmp.zip")
    vecnorm = model.get_env()
    assert isinstance(vecnorm, VecNormalize)
    vecnorm.save(str(ck / "latest_vecnorm_tmp.pkl"))
    (ck / "latest_tmp.zip").replace(ck / "latest.zip")
    (ck / "latest_vecnorm_tmp.pkl").replace(ck / "latest_vecnorm.pkl")
    (ck / "latest.json").write_text(json.dumps({"steps": steps, "time": time.time(),
                                                "wall_time_s": wall_s}))
    log.info("checkpoint at %d steps in %s", steps, ck)


def train(cfg: TrainConfig, run_dir: Path, resume: bool = False,
          command: str | None = None, ship: bool = False,
          eval_policy: bool = True) -> dict[str, Any]:
    """Train (or resume) in ``run_dir``; returns the exported policy's metadata.

    ``eval_policy=False`` skips the task-metric evaluations before and after
    (for quick checks); the periodic ones still follow ``eval_every``.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    _log_to(run_dir / "train.log")
    torch.set_num_threads(cfg.threads)
    cfg_file = run_dir / "config.json"
    if resume:
        if not cfg_file.is_file():
            raise FileNotFoundError(f"{run_dir} has no config.json to resume from")
        saved = json.loads(cfg_file.read_text())
        saved.update({"total_steps": cfg.total_steps, "time_limit_min": cfg.time_limit_min})
        cfg = TrainConfig(**saved)
    else:
        if cfg.init_from:
            cfg = _source_shape(cfg)
        cfg_file.write_text(json.dumps(asdict(cfg), indent=1))
    command = command or "swarmlink train controller"
    command_file = run_dir / "command.txt"
    if resume and command_file.is_file():
        command = f"{command_file.read_text().strip()}  (resumed: {command})"
    elif not resume:
        command_file.write_text(command + "\n")
    venv = make_vec_env(cfg)
    ck = run_dir / "checkpoints"
    start_steps = 0
    if resume and (ck / "latest.zip").is_file():
        env = VecNormalize.load(str(ck / "latest_vecnorm.pkl"), venv)
        model = PPO.load(ck / "latest.zip", env=env, device="cpu")
        start_steps = model.num_timesteps
        log.info("resumed %s at %d steps", run_dir, start_steps)
    elif cfg.init_from:
        env, model = _initialised_model(cfg, venv, run_dir)
    else:
        env = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0,
                           gamma=cfg.gamma)
        model = PPO(
            "MlpPolicy", env, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
            batch_size=cfg.batch_size, n_epochs=cfg.n_epochs, gamma=cfg.gamma,
            gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range, ent_coef=cfg.ent_coef,
            vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm, seed=cfg.seed,
            device="cpu", tensorboard_log=str(run_dir / "tb"),
            policy_kwargs={"net_arch": {"pi": list(cfg.net_arch), "vf": list(cfg.net_arch)},
                           "activation_fn": torch.nn.ReLU, "log_std_init": cfg.log_std_init},
        )
        if cfg.init_policy:
            load_actor(model, env, cfg.init_policy, cfg.action_base)
    log.info("training %s: %d vehicle slots over fleets %s, %d -> %d steps", run_dir,
             venv.num_envs, cfg.fleets, start_steps, cfg.total_steps)
    prior_wall = _previous_wall(run_dir) if resume else 0.0
    monitor = TrainingMonitor(run_dir, cfg, start_steps, prior_wall)
    started = time.monotonic()
    baseline = evaluate_policy(None, safety_filter=cfg.safety_filter) if eval_policy else {}
    cloned: dict[str, float] = {}
    callbacks: list[BaseCallback] = [monitor]
    if cfg.density_curriculum > 0.0:
        callbacks.append(DensityCurriculum(venv.envs, cfg.total_steps, cfg.density_curriculum))
    if start_steps == 0:
        if cfg.bc_steps and not (resume and (ck / "latest.zip").is_file()):
            cloned = behaviour_clone(model, env, cfg)
            save_checkpoint(model, run_dir, 0, time.monotonic() - started)
        if eval_policy:  # the starting point competes for "best" too
            monitor.evaluate(0, model)
        if cfg.critic_warmup_rollouts:
            callbacks.append(CriticWarmup(cfg.critic_warmup_rollouts))
    remaining = max(0, cfg.total_steps - start_steps)
    if remaining:
        with stop_on_signals(monitor):
            model.learn(total_timesteps=remaining, callback=callbacks,
                        reset_num_timesteps=False, tb_log_name="ppo")
    wall = time.monotonic() - started
    save_checkpoint(model, run_dir, model.num_timesteps, prior_wall + wall)
    # Stopped by a signal, the user wants out: the checkpoint and policy, no long evaluation.
    evaluate_end = eval_policy and monitor.stop_signal is None
    final = monitor.evaluate(model.num_timesteps, model) if evaluate_end else {}
    policy = export_policy(model, env, cfg)
    meta = {
        "command": command,
        "steps": int(model.num_timesteps),
        "seed": cfg.seed,
        "config": asdict(cfg),
        "wall_time_s": round(prior_wall + wall, 1),
        "stopped_by_budget": monitor.stopped_by_budget,
        "stopped_by_signal": (None if monitor.stop_signal is None
                              else signal.Signals(monitor.stop_signal).name),
        "behaviour_cloning": cloned or None,
        "evaluation": {"ppo": final, "guidance": baseline,
                       "note": "fixed scenarios of policies.train.eval_scenarios, "
                               "flown at the SITL's 240 Hz autopilot rate"},
        "torch": torch.__version__,
    }
    policy.save(run_dir / "policy" / "ppo_swarm", meta)
    if ship:
        for suffix in (".pt", ".json"):
            shutil.copy(run_dir / "policy" / f"ppo_swarm{suffix}",
                        DEFAULT_POLICY.with_suffix(suffix))
        log.info("shipped the policy to %s.{pt,json}", DEFAULT_POLICY)
    env.close()
    return meta


def load_actor(model: PPO, env: VecNormalize, policy_path: str, action_base: str) -> None:
    """Copy a policy file's actor weights and observation statistics into a new ``model``.

    The policy must have this run's observation layout and network shape; the
    statistics are given a large count so that training moves them slowly.
    """
    policy = load_policy(policy_path)
    if policy.action_spec.base != action_base:
        raise PolicyFileError(f"{policy_path}: its actions correct {policy.action_spec.base!r}, "
                         f"this run's {action_base!r} (set --action-base "
                         f"{policy.action_spec.base})")
    if policy.obs_spec.size != model.observation_space.shape[0]:
        raise PolicyFileError(f"{policy_path}: observes {policy.obs_spec.size} features, this run "
                         f"{model.observation_space.shape[0]} (set --neighbours "
                         f"{policy.obs_spec.neighbours})")
    mine = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    mine.append(model.policy.action_net)
    theirs = [m for m in policy.network if isinstance(m, torch.nn.Linear)]
    if [m.weight.shape for m in mine] != [m.weight.shape for m in theirs]:
        raise PolicyFileError(f"{policy_path}: its network {[m.out_features for m in theirs][:-1]} "
                         "is not this run's --net-arch")
    with torch.no_grad():
        for dst, src in zip(mine, theirs, strict=True):
            dst.load_state_dict(src.state_dict())
    env.obs_rms.mean = policy.obs_mean.astype(np.float64)
    env.obs_rms.var = (policy.obs_std.astype(np.float64) ** 2)
    env.obs_rms.count = 1e6
    log.info("actor and observation statistics from %s (%s steps)", policy_path,
             policy.metadata.get("steps", "?"))


def _source_shape(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the network shape (layers, neighbours observed) of the run it starts from."""
    source = Path(cfg.init_from or "") / "config.json"
    if not source.is_file():
        raise FileNotFoundError(f"{cfg.init_from} has no config.json to start from")
    saved = json.loads(source.read_text())
    return replace(cfg, net_arch=list(saved.get("net_arch", cfg.net_arch)),
                   neighbours=int(saved.get("neighbours", cfg.neighbours)))


def _initialised_model(cfg: TrainConfig, venv: VehicleVecEnv,
                       run_dir: Path) -> tuple[VecNormalize, PPO]:
    """A new run's model from another run's latest checkpoint, under this run's PPO settings."""
    source = Path(cfg.init_from or "") / "checkpoints"
    if not (source / "latest.zip").is_file():
        raise FileNotFoundError(f"{cfg.init_from} has no checkpoint to start from")
    env = VecNormalize.load(str(source / "latest_vecnorm.pkl"), venv)
    env.training, env.norm_reward = True, True
    model = PPO.load(source / "latest.zip", env=env, device="cpu", custom_objects={
        "learning_rate": cfg.learning_rate, "clip_range": cfg.clip_range, "n_steps": cfg.n_steps,
        "batch_size": cfg.batch_size, "n_epochs": cfg.n_epochs, "ent_coef": cfg.ent_coef,
        "tensorboard_log": str(run_dir / "tb")})
    log.info("starting from %s at its %d steps", cfg.init_from, model.num_timesteps)
    model.num_timesteps = 0
    return env, model


def export_checkpoint(run_dir: Path, ship: bool = False, command: str | None = None,
                      evaluate: bool = True, best: bool = False,
                      action: dict[str, float] | None = None) -> dict[str, Any]:
    """Export the latest checkpoint of ``run_dir`` (or, with ``best``, its best periodic
    evaluation) as a policy, and optionally ship it.

    For a run that was stopped before it finished, or to ship an earlier
    checkpoint: the metadata records the steps, the run's configuration and
    wall time, and (with ``evaluate``) fresh figures beside guidance and ORCA.
    """
    ck = run_dir / "checkpoints"
    if not (ck / "latest.zip").is_file():
        raise FileNotFoundError(f"{run_dir} has no checkpoint to export")
    cfg = TrainConfig(**json.loads((run_dir / "config.json").read_text()))
    state = json.loads((ck / "latest.json").read_text())
    trained_steps = int(state.get("steps", 0))
    if best:
        best_file = run_dir / "best" / "ppo_swarm"
        if not best_file.with_suffix(".json").is_file():
            raise FileNotFoundError(f"{run_dir} has no best evaluation to export")
        policy = load_policy(best_file)
        steps = int(policy.metadata["steps"])
        selected = (f"the best periodic evaluation of the run (completion, then collisions, "
                    f"near-misses, time), at {steps} of the {trained_steps} steps trained")
    else:
        model = PPO.load(ck / "latest.zip", device="cpu")
        with (ck / "latest_vecnorm.pkl").open("rb") as f:
            vecnorm = pickle.load(f)
        policy = export_policy(model, vecnorm, cfg)
        steps, selected = int(model.num_timesteps), "the latest checkpoint"
    trained_action = asdict(policy.action_spec)
    if action:
        policy.action_spec = replace(policy.action_spec, **action)
    started_by = run_dir / "command.txt"
    meta = {
        "command": (started_by.read_text().strip() if started_by.is_file()
                    else "swarmlink train controller"),
        "exported_with": command,
        "steps": steps,
        "steps_trained": trained_steps,
        "selected": selected,
        "seed": cfg.seed,
        "config": asdict(cfg),
        "wall_time_s": state.get("wall_time_s"),
        "exported_from": "checkpoint",
        "action_changed_at_export": ({"trained_with": trained_action, "changed": action}
                                     if action else None),
        "evaluation": ({"ppo": evaluate_policy(policy, safety_filter=cfg.safety_filter),
                        "guidance": evaluate_policy(None, safety_filter=cfg.safety_filter),
                        "orca": evaluate_policy("orca", safety_filter=cfg.safety_filter),
                        "note": "fixed scenarios of policies.train.eval_scenarios, flown at "
                                "the SITL's 240 Hz autopilot rate"} if evaluate else {}),
        "torch": torch.__version__,
    }
    policy.save(run_dir / "policy" / "ppo_swarm", meta)
    if ship:
        for suffix in (".pt", ".json"):
            shutil.copy(run_dir / "policy" / f"ppo_swarm{suffix}",
                        DEFAULT_POLICY.with_suffix(suffix))
    return meta


def _previous_wall(run_dir: Path) -> float:
    """Wall time the run had spent up to its latest checkpoint [s] (0 if unknown)."""
    f = run_dir / "checkpoints" / "latest.json"
    if not f.is_file():
        return 0.0
    return float(json.loads(f.read_text()).get("wall_time_s") or 0.0)


def _log_to(path: Path) -> None:
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.INFO)


def command_line(argv: list[str] | None = None) -> str:
    """The exact command that started this process, for the policy's metadata."""
    argv = sys.argv if argv is None else argv
    return "swarmlink " + shlex.join(argv[1:]) if argv[1:3] == ["train", "controller"] else \
        shlex.join(argv)
