"""The task subcommands: ``rollout``, ``calibrate``, ``start-states``, ``bench`` and ``demo``.

Handlers import MuJoCo and torch lazily, so ``clothlift --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json

from cloth_env.envs.observations import OBS_MODES
from cloth_env.tasks import task_ids
from clothlift.cli.common import HelpFormatter, json_object
from clothlift.cli.fields import add_field_flags, fields_of

BENCH_TARGETS = """\
benchmarks of this machine (each result also records the machine it ran on):
  sim        the simulator: physics steps/s and real-time factor of the default
             (21x21) and thesis (51x51) cloth while a grasp drags it in a
             circle; depth frames/s at 128 and 1080 px; generator samples/s of
             one worker, with the settled samples' edge stretch
  estimator  the depth -> mesh estimator (GAT, pixel-feature GAT, MLP
             baseline): batch-1 latency (ms, Hz) and batched throughput
             (samples/s) at the default and thesis sizes, on the CPU and on
             CUDA when available
  env        ClothLift-v0: steps/s in every action x observation mode, with
             the shares of physics, depth rendering and estimation; and
             ClothFlatten-v0 / ClothFold-v0 in their default action mode"""


def _bench(args: argparse.Namespace) -> int:
    if args.target == "sim":
        from cloth_env.bench.sim import bench_sim

        result = bench_sim(quick=args.quick)
    elif args.target == "estimator":
        from estimator.bench import bench_estimator

        result = bench_estimator(repeats=10, thesis_repeats=2) if args.quick else bench_estimator()
    elif args.random_steps:
        from cloth_env.bench.env import random_steps_check

        result = random_steps_check(args.random_steps, small=args.small)
    else:
        from cloth_env.bench.env import bench_env

        result = bench_env(quick=args.quick)
    print(json.dumps(result, indent=1) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from clothlift.demo import run_demo

    for path in run_demo(args.out, samples=args.samples, seed=args.seed):
        print(f"wrote {path}")
    return 0


def _rollout(args: argparse.Namespace) -> int:
    from cloth_env.envs.policies import learned_obs_mode
    from cloth_env.envs.rollout import rollout

    if args.obs_mode is None:  # a learned policy reads what it was trained on, everything else the true mesh
        args.obs_mode = learned_obs_mode(args.env) if args.policy == "learned" else "mesh_true"
    summary = rollout(args.env, args.policy, args.obs_mode, args.episodes, args.seed, args.out, args.workers,
                      json.loads(args.env_kwargs) if args.env_kwargs else None, progress=not args.no_progress)
    print(json.dumps(summary, indent=1) if args.json else
          f"{args.env} {args.policy} on {args.obs_mode}: {summary['episodes']} episodes, success rate "
          f"{summary['success_rate']:.2f}, mean return {summary['mean_return']:.3f}, mean final score "
          f"{summary['mean_final_score']:.3f}")
    return 0


def _train_policy(args: argparse.Namespace) -> int:
    from cloth_env.envs.imitation import ImitationConfig, train_policy

    result = train_policy(ImitationConfig(**fields_of(args, args.config_fields)), progress=not args.no_progress)
    print(json.dumps(result, indent=1) if args.json else result["model"])
    return 0


def _finetune_policy(args: argparse.Namespace) -> int:
    from cloth_env.envs.finetune import FinetuneConfig, finetune_policy

    result = finetune_policy(FinetuneConfig(**fields_of(args, args.config_fields)), progress=not args.no_progress)
    print(json.dumps(result) if args.json else f"fine-tuned policy: {result['model']} (iteration "
          f"{result['iteration'] + 1}, mean sampled score {result['mean_score']:.3f})")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from cloth_env.envs.calibrate import measure_cap

    env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    for cap in args.caps:
        result = measure_cap(cap, args.count, args.start_states, tuple(args.grasps), **env_kwargs)
        print(json.dumps({**result, "env_kwargs": env_kwargs}), flush=True)
    return 0


def _start_states(args: argparse.Namespace) -> int:
    from cloth_env.envs.start_states import fill_cache, write_flat_set
    from cloth_env.sim.config import ClothConfig, SceneConfig

    scene = SceneConfig(cloth=ClothConfig(grid_n=args.grid))
    if args.flat_set:
        print(write_flat_set(args.flat_set, args.count, args.pool_seed, scene))
    else:
        print(fill_cache(args.count, args.pool_seed, scene, workers=args.workers))
    return 0


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add the task subcommands to the ``clothlift`` subparsers (each sets ``func``)."""
    from cloth_env.envs.calibrate import GRASPS

    p = sub.add_parser("bench", help="benchmarks of this machine, printed as JSON with --json",
                       description=BENCH_TARGETS)
    p.add_argument("target", choices=("sim", "estimator", "env"), help="what to measure (see above)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run, noisier figures)")
    p.add_argument("--random-steps", type=int, default=0, metavar="N",
                   help="env: instead, N random steps of every ClothLift-v0 mode, counting observations that are "
                        "non-finite or outside the observation space (must be 0); 0: off")
    p.add_argument("--small", action="store_true", help="--random-steps on the tests' 9x9 cloth and 32x32 depth")
    p.set_defaults(func=_bench)

    p = sub.add_parser("demo", help="the main job on the embedded defaults: simulate, render, estimate, plot")
    p.add_argument("--out", default="out/demo", help="output directory")
    p.add_argument("--samples", type=int, default=4, help="samples to generate")
    p.add_argument("--seed", type=int, default=0, help="generation and episode seed")
    p.set_defaults(func=_demo)

    p = sub.add_parser("rollout", help="run seeded episodes of a policy on a cloth task and print its success "
                                              "rate, mean return and mean final score")
    p.add_argument("--env", default="ClothFlatten-v0", choices=task_ids(), help="registered task id")
    p.add_argument("--policy", default="scripted",
                   help="random | scripted (the task's, on the observed mesh) | learned (the one shipped for the task, "
                        "clothlift train-policy) | PATH of a stable-baselines3 model .zip")
    p.add_argument("--obs-mode", choices=OBS_MODES, default=None,
                   help="observation mode [default: mesh_true; with --policy learned, the one it was trained on]")
    p.add_argument("--episodes", type=int, default=50,
                   help="episodes (episode k: start state k of the set, seed S + k)")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0")
    p.add_argument("--out", default=None, help="JSON-lines file of finished episodes (rerun to resume) [default: none]")
    p.add_argument("--workers", type=int, default=1, help="parallel environment processes")
    p.add_argument("--env-kwargs", default=None, type=json_object,
                   help='JSON keyword arguments of gymnasium.make [default: start_states "eval"]')
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_rollout)

    from cloth_env.envs.imitation import EXPERTS, LEARNED_OBS_MODES, METHODS, PLACE_ANCHORS, POLICIES, ImitationConfig

    p = sub.add_parser("train-policy", help="imitate a task's oracle on estimated meshes: demonstrations, behaviour "
                                            "cloning and DAgger rounds into an SB3 model (resumable)",
                       formatter_class=HelpFormatter)
    widths = {"type": int, "nargs": "+"}
    names = add_field_flags(p, ImitationConfig, custom={
        "env": {"choices": task_ids()}, "obs_mode": {"choices": LEARNED_OBS_MODES}, "method": {"choices": METHODS},
        "policy": {"choices": POLICIES}, "place_anchor": {"choices": PLACE_ANCHORS}, "expert": {"choices": EXPERTS},
        "net_arch": widths, "critic_arch": widths,
        "env_kwargs": {"type": lambda t: json.loads(json_object(t)), "metavar": "JSON"}})
    p.add_argument("--json", action="store_true", help="print the last round's figures as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or per-round lines")
    p.set_defaults(func=_train_policy, config_fields=names)

    from cloth_env.envs.finetune import FinetuneConfig

    p = sub.add_parser("finetune-policy", help="RL fine-tuning of a cloned pointer policy: PPO on its vertex choices "
                                               "with a KL penalty to the clone (resumable)",
                       formatter_class=HelpFormatter)
    names = add_field_flags(p, FinetuneConfig, custom={
        "env": {"choices": task_ids()}, "obs_mode": {"choices": LEARNED_OBS_MODES},
        "env_kwargs": {"type": lambda t: json.loads(json_object(t)), "metavar": "JSON"}})
    p.add_argument("--json", action="store_true", help="print the last iteration's figures as JSON")
    p.add_argument("--no-progress", action="store_true", help="no per-iteration lines")
    p.set_defaults(func=_finetune_policy, config_fields=names)

    p = sub.add_parser("calibrate", help="ClothLift-v0's height cap: the share of start states one grasp of the "
                                         "centre (or a corner) lifts whole, one JSON line a cap")
    p.add_argument("--caps", type=float, nargs="+", default=[0.40], help="height caps to measure (m)")
    p.add_argument("--count", type=int, default=30, help="start states (pool indices 0..count-1)")
    p.add_argument("--start-states", default="cache", help="'cache' or a dataset directory / .npy file")
    p.add_argument("--grasps", nargs="+", default=list(GRASPS), choices=GRASPS, help="grasps to measure")
    p.add_argument("--env-kwargs", default=None, type=json_object,
                   help='more ClothLiftEnv keywords as JSON, e.g. \'{"lift_speed": 0.5}\' [default: none]')
    p.set_defaults(func=_calibrate)

    p = sub.add_parser("start-states", help="pre-generate the start-state cache of the cloth tasks (or write a "
                                            "flat evaluation set)")
    p.add_argument("--count", type=int, default=200, help="pool states (the tasks' start_pool_size)")
    p.add_argument("--pool-seed", type=int, default=0, help="the tasks' start_pool_seed")
    p.add_argument("--grid", type=int, default=21, help="vertices per cloth side")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--flat-set", metavar="OUT", help="instead: write --count flat states (seed --pool-seed) as a "
                                                     "state store, like the shipped flat evaluation set "
                                                     "[default: fill the cache]")
    p.set_defaults(func=_start_states)
