"""``clothlift``: generate and inspect cloth data, train and evaluate the estimator, benchmark, demo.

Every handler imports its heavy modules (MuJoCo, torch) lazily, so ``clothlift --help`` is fast. Expected
errors (a missing or corrupt dataset or checkpoint, a bad argument) print one ``clothlift: error: ...`` line
and exit with status 2; ``--debug`` (or ``CLOTHLIFT_DEBUG=1``) shows their traceback
(`estimator.cli.run_command`).
"""

from __future__ import annotations

import argparse
import json
import sys


def _generate(args: argparse.Namespace) -> int:
    import dataclasses

    from cloth_env.data.generator import GeneratorConfig, generate_dataset
    from cloth_env.sim.config import scene_preset
    from estimator.dataset.parts import parse_shard_range

    scene = scene_preset(args.preset)
    if args.image_size:
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.image_size,
                                                                      height=args.image_size))
    config = GeneratorConfig(scene=scene, two_handed_share=args.two_handed_share, shard_size=args.shard_size)
    shards = parse_shard_range(args.shards) if args.shards else None
    manifest = generate_dataset(args.out, args.samples, config, seed=args.seed, workers=args.workers,
                                show_progress=not args.no_progress, shards=shards, ray_address=args.ray)
    if shards is not None:
        print(f"{args.out}: shards {shards[0]} to {shards[1] - 1} of a {manifest['samples']}-sample dataset; join "
              "the parts with `clothlift merge OUT PART...`")
        return 0
    splits = {k: len(v) for k, v in manifest["splits"].items()}
    print(f"{args.out}: {manifest['num_samples']} samples in {len(manifest['shards'])} shards, splits {splits}")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from estimator.dataset.parts import merge_parts

    manifest = merge_parts(args.out, args.parts)
    splits = {k: len(v) for k, v in manifest["splits"].items()}
    print(f"{args.out}: {manifest['num_samples']} samples in {len(manifest['shards'])} shards, splits {splits}")
    return 0


def _compact(args: argparse.Namespace) -> int:
    from estimator.dataset.states import compact_dataset

    index = compact_dataset(args.data, args.out)
    print(f"{args.out}: {index['num_states']} states in {len(index['shards'])} shards")
    return 0


def _render(args: argparse.Namespace) -> int:
    import dataclasses

    from cloth_env.data.views import ViewConfig, render_views
    from estimator.dataset.states import read_states_index

    camera = None
    if args.image_size:
        from cloth_env.data.generator import generator_from_dict

        scene = generator_from_dict(read_states_index(args.store)["generator"]).scene
        camera = dataclasses.replace(scene.camera, width=args.image_size, height=args.image_size)
    config = ViewConfig(views=args.views, mirror_prob=args.mirror_prob, max_shift=args.max_shift, seed=args.seed)
    manifest = render_views(args.store, args.out, config, camera, show_progress=not args.no_progress)
    print(f"{manifest['directory']}: {manifest['num_samples']} samples ({manifest['num_states']} states x "
          f"{manifest['views_per_state']} views) in {len(manifest['shards'])} shards")
    return 0


def _show(args: argparse.Namespace) -> int:
    from cloth_env.data.figures import save_sample_figure
    from estimator.dataset.storage import open_dataset

    data = open_dataset(args.data, args.split)
    if not -len(data) <= args.index < len(data):
        raise ValueError(f"--index {args.index} is out of range: {args.data} [{args.split or 'all'}] has "
                         f"{len(data)} samples")
    sample = data[args.index]
    title = f"{args.data} [{args.split or 'all'} #{args.index}] sequence {sample.sequence} step {sample.step}"
    print(save_sample_figure(sample.depth, sample.vertices, args.out, title))
    return 0


def _stats(args: argparse.Namespace) -> int:
    from cloth_env.data.stats import dataset_stats
    from estimator.dataset.storage import open_dataset

    print(json.dumps(dataset_stats(open_dataset(args.data, args.split)), indent=1))
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.target == "sim":
        from cloth_env.bench.sim import bench_sim

        result = bench_sim(quick=args.quick)
    elif args.target == "estimator":
        from estimator.bench import bench_estimator

        result = bench_estimator(repeats=10, thesis_repeats=2) if args.quick else bench_estimator()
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


def build_parser() -> argparse.ArgumentParser:
    from cloth_env.data.ray_pool import add_ray_option
    from estimator.cli import HelpFormatter, add_debug_option

    parser = argparse.ArgumentParser(prog="clothlift", description=__doc__.splitlines()[0],
                                     formatter_class=HelpFormatter)
    add_debug_option(parser, top_level=True)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("generate", help="simulate random pick-lift-drag-release sequences into a dataset")
    p.add_argument("--out", required=True, help="dataset directory (created; rerun the same command to resume)")
    p.add_argument("--samples", type=int, required=True, help="number of settled cloth states to write")
    p.add_argument("--workers", type=int, default=1, help="parallel simulator processes (data does not depend on it)")
    p.add_argument("--seed", type=int, default=0, help="generation seed")
    p.add_argument("--preset", choices=("default", "thesis"), default="default",
                   help="default: 21x21 cloth, 128x128 depth; thesis: 51x51 cloth, 1080x1080 depth")
    p.add_argument("--image-size", type=int,
                   help="depth image side in pixels, overriding the preset's [default: the preset's]")
    p.add_argument("--two-handed-share", type=float, default=0.2, help="share of two-handed actions")
    p.add_argument("--shard-size", type=int, default=50, help="samples per shard file")
    p.add_argument("--shards", metavar="A:B",
                   help="write only shards A to B-1 of the dataset the full command makes, as a part for "
                        "`clothlift merge` [default: all shards]")
    add_ray_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_generate)

    p = sub.add_parser("merge", help="join parts made with `generate --shards A:B` into one dataset")
    p.add_argument("out", help="dataset directory to write")
    p.add_argument("parts", nargs="+", help="part directories (together they must hold every shard once)")
    p.set_defaults(func=_merge)

    p = sub.add_parser("compact", help="add the whole shards of a generated dataset to a state store (vertex "
                                       "states at 0.1 mm, no images: small enough to commit)")
    p.add_argument("data", help="a `clothlift generate` directory (may still be generating)")
    p.add_argument("out", help="the state store directory (created, or grown by the shards it lacks)")
    p.set_defaults(func=_compact)

    p = sub.add_parser("render", help="render a state store into a dataset, several views (turned, mirrored, "
                                      "moved) a state")
    p.add_argument("store", help="a state store directory (`clothlift compact`)")
    p.add_argument("--out", help="dataset directory to write (rerun the same command to resume, or after the "
                                 "store grew) [default: a directory in the clothlift cache]")
    p.add_argument("--views", type=int, default=8, help="views per state (view 0 is the state as simulated)")
    p.add_argument("--mirror-prob", type=float, default=0.5, help="probability that a further view is mirrored")
    p.add_argument("--max-shift", type=float, default=0.1, help="largest move of a view along each table axis (m)")
    p.add_argument("--image-size", type=int, help="depth image side in pixels [default: the store's camera]")
    p.add_argument("--seed", type=int, default=0, help="seed of the view draws")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_render)

    p = sub.add_parser("show", help="plot one sample: depth image beside its 3D mesh")
    p.add_argument("data", help="dataset directory")
    p.add_argument("--index", type=int, default=0, help="sample index inside the split")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="split [default: all samples]")
    p.add_argument("--out", required=True, help="output PNG file")
    p.set_defaults(func=_show)

    p = sub.add_parser("stats", help="wrinkle and layer-interpenetration figures of a dataset (JSON)")
    p.add_argument("data", help="dataset directory")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="split [default: all samples]")
    p.set_defaults(func=_stats)

    p = sub.add_parser("bench", help="benchmarks of this machine, printed as JSON with --json",
                       description=BENCH_TARGETS)
    p.add_argument("target", choices=("sim", "estimator", "env"), help="what to measure (see above)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run, noisier figures)")
    p.set_defaults(func=_bench)

    p = sub.add_parser("demo", help="the main job on the embedded defaults: simulate, render, estimate, plot")
    p.add_argument("--out", default="out/demo", help="output directory")
    p.add_argument("--samples", type=int, default=4, help="samples to generate")
    p.add_argument("--seed", type=int, default=0, help="generation and episode seed")
    p.set_defaults(func=_demo)

    from cloth_env.data.collect import add_collect_subcommand
    from cloth_env.envs.rollout import add_rollout_subcommand
    from estimator.cli import add_subcommands

    add_subcommands(sub)
    add_collect_subcommand(sub)
    add_rollout_subcommand(sub)
    for command in sub.choices.values():  # every subcommand: defaults in its help, --debug after it too
        command.formatter_class = HelpFormatter
        add_debug_option(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``clothlift ARGV``; return the exit status (2 for an expected error, see the module docstring)."""
    from estimator.cli import run_command

    return run_command(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
