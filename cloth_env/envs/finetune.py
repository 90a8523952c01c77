"""RL fine-tuning of a cloned pointer policy: PPO on its vertex choices, held near the clone by a KL penalty.

A cloned `cloth_env.envs.pointer_policy.PointerActor` acts by an argmax over vertices, so TD3's critic gradient
does not reach it. The fine-tuning makes it a stochastic policy instead: each gripper's pick vertex is drawn from
the softmax of its pick logits over ``temperature``, the place vertex (``place_anchor="vertex"``) from the place
logits at the drawn pick the same way, and the place offset from a Gaussian of ``offset_std`` sides about the
head's offset. Each iteration runs ``group`` episodes from each of ``starts`` start states (the same seed, so
they differ only by the policy's draws) and scores every episode by its return (the fold's is its unclipped
final score, the flatten's its gain in coverage). An episode's advantage is its return less its group's mean
(the group is the baseline, so no critic is learned: the group-relative advantage of GRPO, Shao et al. 2024,
here over the iteration's standard deviation rather than the group's), and every step of the episode takes it.
The actor then takes ``epochs`` Adam steps of PPO's clipped surrogate (Schulman et al. 2017) on the
iteration's steps plus ``kl_weight`` times the KL divergence from the cloned actor's distribution at the same
states, which keeps the fine-tuned policy near the demonstrations' behaviour where the few episodes say nothing.

The saved ``model.zip`` is the same SB3 TD3 file as the clone's (``TD3.load`` reads it; it acts by the argmax, as
the clone does); ``checkpoint.pt`` beside it holds the optimiser, the iteration and the curve, so an interrupted
run resumes at the iteration it was in. Episodes run in ``workers`` spawned processes.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

_WORKER: dict[str, Any] = {}


@dataclass(frozen=True)
class FinetuneConfig:
    """Options of `finetune_policy` (``clothlift finetune-policy`` takes one flag a field)."""

    env: str = "ClothFold-v0"
    """The task's gymnasium id."""
    obs_mode: str = "mesh_tracked"
    """What the policy reads: the observation mode it was cloned on."""
    init: str = ""
    """The cloned pointer policy's SB3 ``model.zip`` (``clothlift train-policy --policy pointer``); empty: the
    shipped learned policy of ``env`` on ``obs_mode``."""
    out: str = "runs/finetune"
    """Run directory: ``model.zip`` with ``model.json``, ``checkpoint.pt``, ``curve.csv``, ``curve.png``."""
    iterations: int = 20
    """Rounds of episodes, each followed by the policy's update."""
    starts: int = 8
    """Start states an iteration (seeds ``seed_base + iteration * starts + k``)."""
    group: int = 4
    """Episodes from each start state (the group whose mean is the baseline)."""
    epochs: int = 4
    """Adam steps on each iteration's steps (all of them a step)."""
    lr: float = 1e-4
    """Adam learning rate."""
    clip: float = 0.2
    """PPO's clip of the probability ratio."""
    kl_weight: float = 0.1
    """Weight of the KL divergence from the cloned policy (per step, nats)."""
    temperature: float = 1.0
    """The logits' divisor in the sampled policy (above 1: more exploration than the clone's own softmax)."""
    offset_std: float = 0.01
    """Standard deviation of the sampled place offset (sides)."""
    workers: int = 2
    """Processes running the episodes (spawned; one torch thread each)."""
    seed_base: int = 200_000
    """First training seed: away from the evaluation set's and the imitation rounds' seeds."""
    seed: int = 0
    """Seeds the policy's draws and the update."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keywords of ``gymnasium.make`` (other than ``obs_mode``)."""

    def __post_init__(self) -> None:
        if min(self.iterations, self.starts, self.epochs, self.workers) < 1 or self.group < 2:
            raise ValueError("need iterations, starts, epochs, workers >= 1 and group >= 2 (a group's mean is the "
                             "baseline)")
        if min(self.lr, self.temperature, self.offset_std) <= 0 or self.clip <= 0 or self.kl_weight < 0:
            raise ValueError("need lr, temperature, offset_std, clip > 0 and kl_weight >= 0")


def sample_choice(actor: Any, encoded: tuple[Any, ...], temperature: float, offset_std: float,
                  generator: Any) -> dict[str, Any]:
    """A draw of the stochastic policy (the module docstring) on ``encoded`` (`PointerActor.encode`'s): ``pick
    (B, G)``, ``place (B, G)`` vertices and ``offset (B, G, 2)`` sides, as `PointerActor.choose` gives them."""
    import torch

    def draw(logits: torch.Tensor) -> torch.Tensor:
        probs = (logits / temperature).softmax(dim=-1)
        return torch.multinomial(probs.flatten(0, 1), 1, generator=generator).view(probs.shape[:2])

    choice = actor.choose(encoded, draw)
    if actor.places:
        choice["offset"] = choice["offset"] + offset_std * torch.randn(choice["offset"].shape, generator=generator)
    return choice


def log_prob_and_kl(actor: Any, reference: Any, obs: Any, choice: dict[str, Any], temperature: float,
                    offset_std: float) -> tuple[Any, Any]:
    """``(B,)`` log-probabilities of ``choice`` under ``actor``'s stochastic policy at ``obs (B, D)``, and the
    ``(B,)`` KL divergences of that policy from ``reference``'s (the clone's) there: the picks' whole
    distributions, the places' and the offsets' at the chosen pick and place."""
    import torch

    from cloth_env.envs.pointer_policy import vertex_offsets

    def heads(net: Any) -> tuple[torch.Tensor, ...]:
        encoded = net.encode(obs)
        pick = net.pick_logits(encoded) / temperature
        if not net.places:
            return (pick,)
        place, offsets = net.place_heads(encoded, choice["pick"])
        return pick, place / temperature, vertex_offsets(offsets, choice["place"])

    mine = heads(actor)
    with torch.no_grad():
        theirs = heads(reference)

    def categorical(logits: torch.Tensor, ref: torch.Tensor, index: torch.Tensor) -> tuple[torch.Tensor, ...]:
        logp, ref_logp = logits.log_softmax(dim=-1), ref.log_softmax(dim=-1)
        taken = torch.gather(logp, 2, index[..., None])[..., 0].sum(dim=1)
        return taken, (logp.exp() * (logp - ref_logp)).sum(dim=-1).sum(dim=1)

    logp, kl = categorical(mine[0], theirs[0], choice["pick"])
    if actor.places:
        if actor.place_anchor == "vertex":
            place_logp, place_kl = categorical(mine[1], theirs[1], choice["place"])
            logp, kl = logp + place_logp, kl + place_kl
        var = offset_std ** 2
        logp = logp - ((choice["offset"] - mine[2]) ** 2).sum(dim=(1, 2)) / (2 * var)
        kl = kl + ((mine[2] - theirs[2]) ** 2).sum(dim=(1, 2)) / (2 * var)
    return logp, kl


def group_advantages(returns: np.ndarray, group: int) -> np.ndarray:
    """``(E,)`` advantages of ``returns (E,)`` in consecutive groups of ``group`` episodes from one start state:
    each return less its group's mean, over the standard deviation of those differences (0 where all are 0)."""
    centred = returns.reshape(-1, group) - returns.reshape(-1, group).mean(axis=1, keepdims=True)
    scale = centred.std()
    return (centred / scale if scale > 1e-9 else centred).ravel()


def _init(env_id: str, obs_mode: str, env_kwargs: dict[str, Any], init: str) -> None:
    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3

    import cloth_env  # noqa: F401  (registers the tasks)

    torch.set_num_threads(1)
    _WORKER["env"] = gym.make(env_id, obs_mode=obs_mode, **env_kwargs)
    _WORKER["actor"] = TD3.load(init, device="cpu").actor.eval()


def _episode(job: tuple[dict[str, Any], int, int, float, float]) -> dict[str, Any]:
    """One sampled episode in a worker: its steps' observations, choices and log-probabilities, its return,
    final score and success, and the CPU seconds it took."""
    import torch

    state, seed, draw_seed, temperature, offset_std = job
    started = time.process_time()
    env, actor = _WORKER["env"], _WORKER["actor"]
    actor.load_state_dict(state)
    generator = torch.Generator().manual_seed(draw_seed)
    obs, info = env.reset(seed=seed)
    steps: dict[str, list[np.ndarray]] = {"observations": [], "pick": [], "place": [], "offset": []}
    total, done = 0.0, False
    while not done:
        with torch.no_grad():
            encoded = actor.encode(torch.as_tensor(obs[None], dtype=torch.float32))
            choice = sample_choice(actor, encoded, temperature, offset_std, generator)
            action = actor.action_of(encoded, choice)[0].numpy()
        steps["observations"].append(obs.astype(np.float32))
        for key in ("pick", "place", "offset"):
            steps[key].append(choice[key][0].numpy())
        obs, reward, terminated, truncated, info = env.step(action)
        total, done = total + float(reward), terminated or truncated
    return {**{k: np.stack(v) for k, v in steps.items()}, "return": total, "score": float(info["score"]),
            "success": bool(info["is_success"]), "cpu_s": time.process_time() - started}


def finetune_policy(config: FinetuneConfig, progress: bool = True) -> dict[str, Any]:
    """PPO fine-tuning of a cloned pointer policy (the module docstring); resumes an interrupted run of the same
    settings in ``config.out``. Returns the last iteration's curve row with ``model``, the saved policy's path."""
    import copy

    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3

    import cloth_env  # noqa: F401  (registers the tasks)
    from cloth_env.data.shard_pool import worker_initargs
    from cloth_env.envs.pointer_policy import PointerActor
    from cloth_env.envs.policies import check_policy_file, info_path, learned_policy_path, policy_info

    env = gym.make(config.env, obs_mode=config.obs_mode, **config.env_kwargs)
    init = config.init or str(learned_policy_path(env))
    if not Path(init).is_file():
        raise FileNotFoundError(f"no policy file {init}: pass --init the model.zip of a `clothlift train-policy "
                                "--policy pointer` run")
    out = Path(config.out)
    settings = out / "config.json"
    saved = json.loads(json.dumps({**asdict(config), "init": init}))
    free = ("iterations", "workers")  # a rerun may go on for more iterations, on any number of workers
    if settings.is_file() and _without(json.loads(settings.read_text()), free) != _without(saved, free):
        raise ValueError(f"{out} holds a run of other settings ({settings}): pass another out, or the same options "
                         f"(but {' and '.join(free)})")
    check_policy_file(init, env)
    model = TD3.load(init, device="cpu")
    if not isinstance(model.actor, PointerActor):
        raise ValueError(f"{init} is not a pointer policy (clothlift train-policy --policy pointer): the "
                         "fine-tuning samples its vertex choices")
    out.mkdir(parents=True, exist_ok=True)
    settings.write_text(json.dumps(saved, indent=1))
    torch.set_num_threads(1)
    torch.manual_seed(config.seed)
    actor, reference = model.actor, copy.deepcopy(model.actor).eval()
    optimiser = torch.optim.Adam(actor.parameters(), lr=config.lr)
    checkpoint = out / "checkpoint.pt"
    curve: list[dict[str, Any]] = []
    if checkpoint.is_file():  # an interrupted run of these settings
        state = torch.load(checkpoint, weights_only=False)
        actor.load_state_dict(state["actor"])
        optimiser.load_state_dict(state["optimiser"])
        curve = state["curve"]
    cpu_seconds = curve[-1]["cpu_hours"] * 3600 if curve else 0.0
    init_args = worker_initargs(_init, (config.env, config.obs_mode, config.env_kwargs, init))
    with mp.get_context("spawn").Pool(config.workers, **init_args) as pool:
        for it in range(len(curve), config.iterations):
            started = time.process_time()
            state_dict = {k: v.clone() for k, v in actor.state_dict().items()}
            seeds = [config.seed_base + it * config.starts + k for k in range(config.starts)]
            jobs = [(state_dict, s, config.seed * 1_000_003 + s * config.group + g, config.temperature,
                     config.offset_std) for s in seeds for g in range(config.group)]
            episodes = pool.map(_episode, jobs)
            returns = np.array([e["return"] for e in episodes])
            advantage = group_advantages(returns, config.group)
            batch = {key: torch.as_tensor(np.concatenate([e[key] for e in episodes]))
                     for key in ("observations", "pick", "place", "offset")}
            steps_advantage = torch.as_tensor(np.concatenate(
                [np.full(len(e["pick"]), a, np.float32) for e, a in zip(episodes, advantage, strict=True)]))
            choice = {k: batch[k] for k in ("pick", "place", "offset")}
            obs = batch["observations"]
            actor.train()
            for epoch in range(config.epochs):
                logp, kl = log_prob_and_kl(actor, reference, obs, choice, config.temperature, config.offset_std)
                if epoch == 0:  # the weights that drew the episodes
                    old_logp = logp.detach()
                ratio = (logp - old_logp).exp()
                surrogate = torch.minimum(ratio * steps_advantage,
                                          ratio.clamp(1 - config.clip, 1 + config.clip) * steps_advantage)
                loss = -surrogate.mean() + config.kl_weight * kl.mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
            actor.eval()
            model.actor_target.load_state_dict(actor.state_dict())
            cpu_seconds += time.process_time() - started + sum(e["cpu_s"] for e in episodes)
            curve.append({"iteration": it, "episodes": (it + 1) * len(jobs),
                          "env_steps": (curve[-1]["env_steps"] if curve else 0) + len(obs),
                          "mean_return": float(returns.mean()),
                          "mean_score": float(np.mean([e["score"] for e in episodes])),
                          "success_rate": float(np.mean([e["success"] for e in episodes])),
                          "kl": float(kl.mean().detach()), "loss": float(loss.detach()),
                          "cpu_hours": cpu_seconds / 3600})
            model.save(out / "model.zip")
            made_from = config.init or f"shipped {Path(init).name}"
            info_path(out / "model.zip").write_text(json.dumps(policy_info(
                env, method="ppo", policy="pointer", init=made_from, iterations=it + 1,
                episodes=curve[-1]["episodes"]), indent=1))
            torch.save({"actor": actor.state_dict(), "optimiser": optimiser.state_dict(), "curve": curve},
                       checkpoint.with_suffix(".tmp"))
            os.replace(checkpoint.with_suffix(".tmp"), checkpoint)
            if progress:
                print(json.dumps(curve[-1]), flush=True)
    env.close()
    _write_curve(out, curve)
    return {**curve[-1], "model": str(out / "model.zip")}


def _without(settings: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    return {k: v for k, v in settings.items() if k not in keys}


def _write_curve(out: Path, curve: list[dict[str, Any]]) -> None:
    """``curve.csv`` and ``curve.png``: every iteration's sampled episodes' mean score and KL from the clone."""
    import csv

    with open(out / "curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, list(curve[0]))
        writer.writeheader()
        writer.writerows(curve)
    from clothlift.core.plotting import plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    episodes = [row["episodes"] for row in curve]
    ax.plot(episodes, [row["mean_score"] for row in curve], "o-", label="mean final score")
    ax.plot(episodes, [row["success_rate"] for row in curve], "s-", label="success rate")
    ax.set_xlabel("fine-tuning episodes (sampled policy)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=120)
    plt.close(fig)
