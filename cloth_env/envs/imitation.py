"""Imitation of the task's oracle on the learner's observation: demonstrations, behaviour cloning and DAgger.

The **oracle** is the task's scripted policy reading the simulator's true mesh: `expert_observation` is the
observation the environment would give on ``mesh_true`` (the same layout as the learner's mesh modes, the true
vertices in place of the estimate), so the oracle can label any state a learner reaches, while the learner reads
only what a robot would have (``mesh_estimated`` or ``mesh_tracked``).

`train_policy` runs rounds: round 0 records the oracle's own episodes (the demonstrations); each later round
(``method="dagger"``) lets the learner act, the oracle acting instead with probability ``beta ** round``, and
records the oracle's action for every state visited (Ross et al. 2011). After each round the learner, the actor of
an SB3 TD3 model (deterministic, ``Box(-1, 1)`` actions), is fitted to all the labels so far by mean squared error
(behaviour cloning), saved as an SB3 ``model.zip`` (``TD3.load`` reads it) with ``model.json`` beside it
(`cloth_env.envs.policies.info_path`: the task, observation mode and action mode it was made for, which
`cloth_env.envs.policies.check_policy_file` holds a user's environment to), and evaluated on the task's evaluation
set. A round's labels are saved as it ends (``round_K.npz``), so an interrupted run resumes at the round it was in.
``curve.csv`` and ``curve.png`` hold the learning curve.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

METHODS = ("bc", "dagger")
"""Imitation methods: behaviour cloning on the demonstrations alone, or DAgger rounds after them."""
LEARNED_OBS_MODES = ("mesh_estimated", "mesh_tracked")
"""The observation modes a learner reads (a robot's: the oracle reads the true mesh)."""


@dataclass(frozen=True)
class ImitationConfig:
    """Options of `train_policy` (``clothlift train-policy`` takes one flag a field)."""

    env: str = "ClothLift-v0"
    """The task's gymnasium id."""
    obs_mode: str = "mesh_estimated"
    """What the learner reads: ``mesh_estimated`` or ``mesh_tracked``."""
    method: str = "dagger"
    """``bc`` (the demonstrations alone) or ``dagger`` (then rounds in which the learner acts)."""
    out: str = "runs/policy"
    """Run directory: the rounds' labels, ``model.zip`` with ``model.json``, ``curve.csv``, ``curve.png``."""
    demo_episodes: int = 20
    """Oracle episodes of round 0."""
    rounds: int = 2
    """DAgger rounds after the demonstrations (``dagger`` only)."""
    round_episodes: int = 10
    """Episodes of each DAgger round."""
    beta: float = 0.5
    """DAgger round k lets the oracle act with probability ``beta ** k``."""
    epochs: int = 300
    """Passes over all the labels so far, after each round."""
    batch_size: int = 64
    """Labels per Adam step."""
    lr: float = 1e-3
    """Adam learning rate of the cloning."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden widths of the actor."""
    critic_arch: tuple[int, ...] = (16,)
    """Hidden widths of TD3's critics, which cloning leaves untrained (small, so that the file stays small)."""
    eval_episodes: int = 20
    """Episodes of the task's evaluation set after each round (episode k from state k, seed k); 0: none."""
    seed: int = 0
    """Seeds the episodes (round r's episode k: seed ``1000 * (r + 1) + k``), the mixing and the weights."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keywords of ``gymnasium.make`` (other than ``obs_mode``)."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.obs_mode not in LEARNED_OBS_MODES:
            raise ValueError(f"obs_mode must be one of {LEARNED_OBS_MODES} (what a robot reads; the oracle reads "
                             f"the true mesh), got {self.obs_mode!r}")
        if min(self.demo_episodes, self.epochs, self.batch_size) < 1 or self.rounds < 0 or self.round_episodes < 1:
            raise ValueError("need demo_episodes, epochs, batch_size, round_episodes >= 1 and rounds >= 0")
        if not 0 <= self.beta <= 1 or self.lr <= 0:
            raise ValueError(f"need 0 <= beta <= 1 and lr > 0, got {self.beta}, {self.lr}")
        object.__setattr__(self, "net_arch", tuple(int(w) for w in self.net_arch))
        object.__setattr__(self, "critic_arch", tuple(int(w) for w in self.critic_arch))


def expert_observation(env: Any) -> np.ndarray:
    """The observation of ``env``'s current state with the simulator's true vertices as its mesh (what the
    environment gives on ``mesh_true``), in the environment's own layout."""
    from cloth_env.envs.observations import MeshTrue

    task = env.unwrapped
    if not task.observation.mesh:
        raise ValueError(f"the oracle labels mesh observations; {task.obs_mode!r} holds no mesh")
    return task.observation_of(MeshTrue(task.layout.num_vertices, task.layout.image_size).observe(task))


def record_round(env: Any, expert: Any, learner: Any | None, episodes: int, seed: int, beta: float
                 ) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Run ``episodes`` episodes (seeds ``seed + k``) acting with ``learner`` (None: the oracle), the oracle
    acting instead with probability ``beta``; return every visited state's observation ``(N, obs)``, the
    oracle's action there ``(N, act)`` and the episodes' final scores."""
    rng = np.random.default_rng(seed)
    observations, labels, scores = [], [], []
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        for policy in (expert, learner):
            if policy is not None and hasattr(policy, "reset"):
                policy.reset(seed + k)
        done = False
        while not done:
            label = np.asarray(expert(expert_observation(env)), dtype=np.float32)
            observations.append(obs.astype(np.float32))
            labels.append(label)
            act = label if learner is None or rng.random() < beta else learner(obs)
            obs, _, terminated, truncated, info = env.step(act)
            done = terminated or truncated
        scores.append(float(info["score"]))
    return np.stack(observations), np.stack(labels), scores


def clone(model: Any, observations: np.ndarray, labels: np.ndarray, epochs: int, batch_size: int, lr: float,
          seed: int) -> float:
    """Fit the actor of the SB3 TD3 ``model`` to ``labels`` ``(N, act)`` in [-1, 1] at ``observations``
    ``(N, obs)`` by mean squared error (Adam); its target actor takes the weights. Returns the last epoch's
    mean loss."""
    import torch

    torch.manual_seed(seed)
    actor = model.actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=lr)
    x = torch.as_tensor(observations, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    loss_sum = 0.0
    actor.train()
    for _ in range(epochs):
        order, loss_sum = torch.randperm(len(x)), 0.0
        for i in range(0, len(x), batch_size):
            batch = order[i:i + batch_size]
            loss = torch.nn.functional.mse_loss(actor(x[batch]), y[batch])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            loss_sum += float(loss.detach()) * len(batch)
    actor.eval()
    model.actor_target.load_state_dict(actor.state_dict())
    return loss_sum / len(x)


def train_policy(config: ImitationConfig, progress: bool = True) -> dict[str, Any]:
    """Demonstrations, then DAgger rounds, each followed by cloning and evaluation (the module docstring).

    Returns the last round's ``{"round", "samples", "loss", "eval": rollout summary or None, "model": path}``.
    """
    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3

    import cloth_env  # noqa: F401  (registers the tasks)
    from cloth_env.envs.policies import SB3Policy, info_path, make_policy, policy_info
    from cloth_env.envs.rollout import rollout

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = out / "config.json"
    saved = {**asdict(config), "net_arch": list(config.net_arch), "critic_arch": list(config.critic_arch)}
    if settings.is_file() and json.loads(settings.read_text()) != json.loads(json.dumps(saved)):
        raise ValueError(f"{out} holds a run of other settings ({settings}): pass another out, or the same options")
    settings.write_text(json.dumps(saved, indent=1))
    torch.set_num_threads(1)
    env = gym.make(config.env, obs_mode=config.obs_mode, **config.env_kwargs)
    expert = make_policy("scripted", env)
    arch = {"pi": list(config.net_arch), "qf": list(config.critic_arch)}
    model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": arch}, seed=config.seed, device="cpu")
    learner = SB3Policy(model)
    rounds = 1 + (config.rounds if config.method == "dagger" else 0)
    observations, labels = [], []
    curve: list[dict[str, Any]] = []
    result: dict[str, Any] = {}
    for r in range(rounds):
        part = out / f"round_{r}.npz"
        if part.is_file():  # a finished round of an interrupted run
            with np.load(part) as data:
                obs, act, scores = data["observations"], data["labels"], list(data["scores"])
        else:
            episodes = config.demo_episodes if r == 0 else config.round_episodes
            obs, act, scores = record_round(env, expert, None if r == 0 else learner, episodes,
                                            1000 * (r + 1) + config.seed, config.beta ** r)
            np.savez(part.with_suffix(".tmp.npz"), observations=obs, labels=act, scores=np.asarray(scores))
            os.replace(part.with_suffix(".tmp.npz"), part)
        observations.append(obs)
        labels.append(act)
        loss = clone(model, np.concatenate(observations), np.concatenate(labels), config.epochs,
                     config.batch_size, config.lr, config.seed + r)
        model.save(out / "model.zip")
        info_path(out / "model.zip").write_text(json.dumps(policy_info(env, method=config.method, rounds=r + 1,
                                                                       samples=int(sum(map(len, observations)))),
                                                           indent=1))
        summary = None
        if config.eval_episodes:
            eval_kwargs = {**config.env_kwargs, "start_states": "eval"}
            summary = rollout(config.env, str(out / "model.zip"), config.obs_mode, config.eval_episodes, 0,
                              out / f"eval_round_{r}.jsonl", 1, eval_kwargs, progress=progress)
        result = {"round": r, "samples": int(sum(len(o) for o in observations)), "round_mean_score":
                  float(np.mean(scores)), "loss": loss, "eval": summary, "model": str(out / "model.zip")}
        curve.append({k: v for k, v in result.items() if k != "eval"}
                     | ({"eval_success_rate": summary["success_rate"], "eval_mean_final_score":
                         summary["mean_final_score"]} if summary else {}))
        if progress:
            print(json.dumps(curve[-1]), flush=True)
    env.close()
    _write_curve(out, curve)
    return result


def _write_curve(out: Path, curve: list[dict[str, Any]]) -> None:
    """``curve.csv`` and ``curve.png``: each round's labels, cloning loss and evaluation."""
    import csv

    keys = list(dict.fromkeys(k for row in curve for k in row))
    with open(out / "curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, keys)
        writer.writeheader()
        writer.writerows(curve)
    from clothlift.core.plotting import plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    rounds = [row["round"] for row in curve]
    ax.plot(rounds, [row["round_mean_score"] for row in curve], "o-", label="the round's episodes")
    if "eval_mean_final_score" in curve[-1]:
        ax.plot(rounds, [float(row.get("eval_mean_final_score", np.nan)) for row in curve], "s-",
                label="evaluation set")
    ax.set_xlabel("round (0: the oracle's demonstrations)")
    ax.set_ylabel("mean final score")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=120)
    plt.close(fig)
