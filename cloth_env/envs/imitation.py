"""Imitation of the task's oracle on the learner's observation: demonstrations, behaviour cloning and DAgger.

The **oracle** is the task's scripted policy reading the simulator's true mesh: `expert_observation` is the
observation the environment would give on ``mesh_true`` (the same layout as the learner's mesh modes, the true
vertices in place of the estimate), so the oracle can label any state a learner reaches, while the learner reads
only what a robot would have (``mesh_estimated`` or ``mesh_tracked``). The **expert** that labels is the oracle
(``expert="oracle"``) or the same scripted policy on the learner's own observation (``expert="scripted"``), whose
choices the learner can tell from what it reads.

`train_policy` runs rounds: round 0 records the expert's own episodes (the demonstrations); each later round
(``method="dagger"``) lets the learner act, the expert acting instead with probability ``beta ** round``, and
records the expert's action for every state visited (Ross et al. 2011). After each round the learner, the actor of
an SB3 TD3 model (deterministic, ``Box(-1, 1)`` actions), is fitted to all the labels so far (behaviour cloning):
SB3's MLP actor by mean squared error on the actions (``policy="mlp"``), or the vertex-pointer actor on the
expert's vertices and offsets (``policy="pointer"``, `cloth_env.envs.pointer_policy`). It is saved as an SB3
``model.zip`` (``TD3.load`` reads it) with ``model.json`` beside it (`cloth_env.envs.policies.info_path`: the
task, observation mode and action mode it was made for, which `cloth_env.envs.policies.check_policy_file` holds a
user's environment to), and evaluated on the task's evaluation set. A round's labels are saved as it ends
(``round_K.npz``, with the CPU seconds it took), so an interrupted run resumes at the round it was in.
``curve.csv`` and ``curve.png`` hold the learning curve.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

METHODS = ("bc", "dagger")
"""Imitation methods: behaviour cloning on the demonstrations alone, or DAgger rounds after them."""
POLICIES = ("mlp", "pointer")
"""Learner networks: SB3's MLP actor on the raw observation, or the vertex-pointer actor
(`cloth_env.envs.pointer_policy`)."""
EXPERTS = ("oracle", "scripted")
"""Who labels: the scripted policy on the true mesh, or on the learner's own observation."""
PLACE_ANCHORS = ("vertex", "picked")
"""Where the pointer actor measures a place from: a chosen vertex (a fold lays a corner on its partner) or the
picked vertex (a flatten drags it)."""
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
    policy: str = "mlp"
    """The learner's network: ``mlp`` (SB3's, on the raw observation) or ``pointer`` (it picks and places on
    vertices of the mesh, `cloth_env.envs.pointer_policy`)."""
    expert: str = "oracle"
    """Who labels the states: ``oracle`` (the task's scripted policy on the true mesh) or ``scripted`` (the same
    policy on the learner's own observation: labels the learner can tell from what it reads)."""
    place_anchor: str = "vertex"
    """``pointer`` only: places measured from a chosen vertex (``vertex``) or from the picked one (``picked``)."""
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
    """Hidden widths of the actor (``mlp``; the ``pointer`` actor's layers are ``net_arch[0]`` wide)."""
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
        if self.policy not in POLICIES or self.place_anchor not in PLACE_ANCHORS or self.expert not in EXPERTS:
            raise ValueError(f"need policy in {POLICIES}, place_anchor in {PLACE_ANCHORS} and expert in {EXPERTS}, "
                             f"got {self.policy!r}, {self.place_anchor!r}, {self.expert!r}")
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


def record_round(env: Any, expert: Any, learner: Any | None, episodes: int, seed: int, beta: float,
                 privileged: bool = True) -> dict[str, np.ndarray]:
    """Run ``episodes`` episodes (seeds ``seed + k``) acting with ``learner`` (None: the expert), the expert
    acting instead with probability ``beta``. The expert reads the true mesh (``privileged``: the oracle,
    `expert_observation`) or the learner's own observation. Returns every visited state's ``observations (N,
    obs)`` (the learner's) and ``expert_observations (N, obs)`` (what the expert read), the expert's action there
    ``labels (N, act)``, the action's pick ``workspaces (N,)`` (m) and the episodes' final ``scores``."""
    rng = np.random.default_rng(seed)
    observations, expert_observations, labels, workspaces, scores = [], [], [], [], []
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        for policy in (expert, learner):
            if policy is not None and hasattr(policy, "reset"):
                policy.reset(seed + k)
        done = False
        while not done:
            seen = expert_observation(env) if privileged else obs
            label = np.asarray(expert(seen), dtype=np.float32)
            observations.append(obs.astype(np.float32))
            expert_observations.append(seen.astype(np.float32))
            labels.append(label)
            workspaces.append(float(getattr(env.unwrapped.action, "workspace", np.nan)))
            act = label if learner is None or rng.random() < beta else learner(obs)
            obs, _, terminated, truncated, info = env.step(act)
            done = terminated or truncated
        scores.append(float(info["score"]))
    return {"observations": np.stack(observations), "expert_observations": np.stack(expert_observations),
            "labels": np.stack(labels), "workspaces": np.asarray(workspaces), "scores": np.asarray(scores)}


def clone(model: Any, data: dict[str, np.ndarray], epochs: int, batch_size: int, lr: float, seed: int) -> float:
    """Fit the actor of the SB3 TD3 ``model`` to the expert's labels in ``data`` (`record_round`'s arrays, the
    rounds so far concatenated) by Adam; its target actor takes the weights. SB3's MLP actor regresses the
    actions ``(N, act)`` in [-1, 1] at the ``observations (N, obs)`` by mean squared error; the pointer actor
    learns the expert's vertices and offsets (`cloth_env.envs.pointer_policy.pointer_loss`). Returns the last
    epoch's mean loss."""
    import torch

    from cloth_env.envs.pointer_policy import PointerActor, pointer_loss, pointer_targets

    torch.manual_seed(seed)
    actor = model.actor
    optimiser = torch.optim.Adam(actor.parameters(), lr=lr)
    x = torch.as_tensor(data["observations"], dtype=torch.float32)
    if isinstance(actor, PointerActor):
        targets = {k: torch.as_tensor(v) for k, v in pointer_targets(
            actor, data["observations"], data["labels"], data["workspaces"]).items()}

        def objective(batch: torch.Tensor) -> torch.Tensor:
            return pointer_loss(actor, x[batch], {k: v[batch] for k, v in targets.items()})
    else:
        y = torch.as_tensor(data["labels"], dtype=torch.float32)

        def objective(batch: torch.Tensor) -> torch.Tensor:
            return torch.nn.functional.mse_loss(actor(x[batch]), y[batch])
    loss_sum = 0.0
    actor.train()
    for _ in range(epochs):
        order, loss_sum = torch.randperm(len(x)), 0.0
        for i in range(0, len(x), batch_size):
            batch = order[i:i + batch_size]
            loss = objective(batch)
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
    if config.policy == "pointer":
        from cloth_env.envs.pointer_policy import PointerPolicy, pointer_layout

        pointer = {**pointer_layout(env, config.place_anchor), "width": config.net_arch[0]}
        model = TD3(PointerPolicy, env, policy_kwargs={"net_arch": arch, "pointer": pointer}, seed=config.seed,
                    device="cpu")
    else:
        model = TD3("MlpPolicy", env, policy_kwargs={"net_arch": arch}, seed=config.seed, device="cpu")
    learner = SB3Policy(model)
    rounds = 1 + (config.rounds if config.method == "dagger" else 0)
    parts: list[dict[str, np.ndarray]] = []
    curve: list[dict[str, Any]] = []
    result: dict[str, Any] = {}
    cpu_seconds = 0.0  # this process's CPU time: recording (kept in the round files), cloning, evaluation
    for r in range(rounds):
        part = out / f"round_{r}.npz"
        if part.is_file():  # a finished round of an interrupted run
            with np.load(part) as saved_round:
                data = dict(saved_round)
        else:
            started = time.process_time()
            episodes = config.demo_episodes if r == 0 else config.round_episodes
            data = record_round(env, expert, None if r == 0 else learner, episodes, 1000 * (r + 1) + config.seed,
                                config.beta ** r, privileged=config.expert == "oracle")
            data["cpu_s"] = np.asarray(time.process_time() - started)
            np.savez(part.with_suffix(".tmp.npz"), **data)  # type: ignore[arg-type]
            os.replace(part.with_suffix(".tmp.npz"), part)
        parts.append(data)
        started = time.process_time()
        merged = {key: np.concatenate([p[key] for p in parts]) for key in ("observations", "expert_observations",
                                                                           "labels", "workspaces")}
        loss = clone(model, merged, config.epochs, config.batch_size, config.lr, config.seed + r)
        samples = len(merged["labels"])
        model.save(out / "model.zip")
        info_path(out / "model.zip").write_text(json.dumps(policy_info(
            env, method=config.method, policy=config.policy, rounds=r + 1, samples=samples), indent=1))
        summary = None
        if config.eval_episodes:
            eval_kwargs = {**config.env_kwargs, "start_states": "eval"}
            summary = rollout(config.env, str(out / "model.zip"), config.obs_mode, config.eval_episodes, 0,
                              out / f"eval_round_{r}.jsonl", 1, eval_kwargs, progress=progress)
        cpu_seconds += float(data["cpu_s"]) + time.process_time() - started
        result = {"round": r, "samples": samples, "round_mean_score": float(np.mean(data["scores"])),
                  "loss": loss, "cpu_hours": cpu_seconds / 3600, "eval": summary, "model": str(out / "model.zip")}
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
    ax.set_xlabel("round (0: the expert's demonstrations)")
    ax.set_ylabel("mean final score")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=120)
    plt.close(fig)
