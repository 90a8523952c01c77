"""The data subcommands: ``generate``, ``merge``, ``compact``, ``render``, ``show``, ``stats``, ``collect``.

Handlers import MuJoCo and torch lazily, so ``clothlift --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json

from cloth_env.envs.observations import OBS_MODES
from cloth_env.sim.config import SCENE_PRESETS
from cloth_env.tasks import task_ids
from clothlift.cli.common import add_ray_option, json_object, worker_count


def _generate(args: argparse.Namespace) -> int:
    import dataclasses

    from cloth_env.data.generator import GeneratorConfig, generate_dataset
    from cloth_env.sim.config import scene_preset
    from cloth_env.sim.material import material_ranges, parse_side_range
    from clothlift.core.parts import parse_shard_range

    scene = scene_preset(args.scene)
    if args.image_size:
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, width=args.image_size,
                                                                      height=args.image_size))
    if args.held_young is not None:
        scene = dataclasses.replace(scene, cloth=dataclasses.replace(scene.cloth, held_young=args.held_young))
    materials = None if args.material == "default" else material_ranges(args.material)
    sides = parse_side_range(args.cloth_side) if args.cloth_side else None
    config = GeneratorConfig(scene=scene, two_gripper_share=args.two_gripper_share, shard_size=args.shard_size,
                             materials=materials, cloth_sides=sides)
    shards = parse_shard_range(args.shards) if args.shards else None
    manifest = generate_dataset(args.out, args.samples, config, seed=args.seed, workers=worker_count(args),
                                show_progress=not args.no_progress, shards=shards, ray_address=args.ray)
    if shards is not None:
        print(f"{args.out}: shards {shards[0]} to {shards[1] - 1} of a {manifest['samples']}-sample dataset; join "
              "the parts with `clothlift merge OUT PART...`")
        return 0
    splits = {k: len(v) for k, v in manifest["splits"].items()}
    print(f"{args.out}: {manifest['num_samples']} samples in {len(manifest['shards'])} shards, splits {splits}")
    return 0


def _merge(args: argparse.Namespace) -> int:
    from clothlift.core.parts import merge_parts

    manifest = merge_parts(args.out, args.parts)
    splits = {k: len(v) for k, v in manifest["splits"].items()}
    print(f"{args.out}: {manifest['num_samples']} samples in {len(manifest['shards'])} shards, splits {splits}")
    return 0


def _compact(args: argparse.Namespace) -> int:
    from clothlift.core.store import compact_dataset

    index = compact_dataset(args.data, args.out)
    print(f"{args.out}: {index['num_states']} states in {len(index['shards'])} shards")
    return 0


def _render(args: argparse.Namespace) -> int:
    import dataclasses

    from cloth_env.data.views import REAL_RIG, ViewConfig, render_views
    from clothlift.core.store import read_states_index

    camera = None
    if args.image_size:
        from cloth_env.data.generator import generator_from_dict

        scene = generator_from_dict(read_states_index(args.store)["generator"]).scene
        camera = dataclasses.replace(scene.camera, width=args.image_size, height=args.image_size)
    config = ViewConfig(views=args.views, mirror_prob=args.mirror_prob, max_shift=args.max_shift, seed=args.seed,
                        depth_model=args.depth_model, **(REAL_RIG if args.real_rig else {}))
    manifest = render_views(args.store, args.out, config, camera, show_progress=not args.no_progress)
    print(f"{manifest['directory']}: {manifest['num_samples']} samples ({manifest['num_states']} states x "
          f"{manifest['views_per_state']} views) in {len(manifest['shards'])} shards"
          + (f", {manifest['rig_redraws']} camera and table redraws" if args.real_rig else ""))
    return 0


def _show(args: argparse.Namespace) -> int:
    from cloth_env.data.figures import save_sample_figure
    from clothlift.core.storage import open_dataset

    data = open_dataset(args.data, args.split)
    if not -len(data) <= args.index < len(data):
        raise ValueError(f"--index {args.index} is out of range: {args.data} [{args.split or 'all'}] has "
                         f"{len(data)} samples")
    sample = data[args.index]
    title = f"{args.data} [{args.split or 'all'} #{args.index}] sequence {sample.sequence} step {sample.step}"
    print(save_sample_figure(sample.depth, sample.vertices, args.out, title))
    return 0


def _stats(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cloth_env.data.stats import dataset_stats, store_stats
    from clothlift.core.storage import open_dataset
    from clothlift.core.store import STATES_NAME

    if (Path(args.data) / STATES_NAME).is_file():  # a state store: its states, every split
        if args.split:
            raise ValueError(f"{args.data} is a state store: --split applies to datasets only")
        print(json.dumps(store_stats(args.data), indent=1))
    else:
        print(json.dumps(dataset_stats(open_dataset(args.data, args.split)), indent=1))
    return 0


def _collect(args: argparse.Namespace) -> int:
    from cloth_env.data.collect import collect_dataset

    env_kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    if args.obs_mode:
        env_kwargs["obs_mode"] = args.obs_mode
    manifest = collect_dataset(args.out, args.samples, args.policy, args.env, env_kwargs, seed=args.seed,
                               shard_size=args.shard_size, workers=worker_count(args),
                               show_progress=not args.no_progress, ray_address=args.ray)
    splits = {k: len(v) for k, v in manifest["splits"].items()}
    print(f"{args.out}: {manifest['num_samples']} samples in {len(manifest['shards'])} shards, splits {splits}")
    return 0


def add_subcommands(sub: argparse._SubParsersAction) -> None:
    """Add the data subcommands to the ``clothlift`` subparsers (each sets ``func``)."""
    p = sub.add_parser("generate", help="simulate random pick-lift-drag-release sequences into a dataset")
    p.add_argument("--out", required=True, help="dataset directory (created; rerun the same command to resume)")
    p.add_argument("--samples", type=int, required=True, help="number of settled cloth states to write")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel simulator processes (data does not depend on it) "
                        "[default: 1; with --ray, every core]")
    p.add_argument("--seed", type=int, default=0, help="generation seed")
    p.add_argument("--scene", "--preset", choices=SCENE_PRESETS, default="default",
                   help="scene preset, default: 21x21 cloth, 128x128 depth; thesis: 51x51 cloth, 1080x1080 depth "
                        "(--preset: the deprecated name)")
    p.add_argument("--image-size", type=int,
                   help="depth image side in pixels, overriding the preset's [default: the preset's]")
    p.add_argument("--two-gripper-share", "--two-handed-share", type=float, default=0.2,
                   help="share of actions with two grippers (--two-handed-share: the deprecated name)")
    p.add_argument("--material", default="default", metavar="default|random|RANGES.json",
                   help="the cloth's material: the scene's; random: one drawn per sequence from the default "
                        "ranges (bending rigidity, density, frictions, damping); or a JSON file of [low, high] "
                        "per field")
    p.add_argument("--cloth-side", metavar="MIN:MAX",
                   help="draw each sequence's cloth side (m) in MIN:MAX, within 0.25:0.6 [default: the scene's, 0.5]")
    p.add_argument("--held-young", type=float, metavar="PA",
                   help="hold a cloth without bending on a stretch-elastic twin of this Young's modulus (Pa) "
                        "instead of its equality edges: 8.5e5 makes 1.15x the samples a second with the same "
                        "median statistics (docs/results.md, \"Held edges as stretch elasticity\") [default: off]")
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
    p.add_argument("--depth-model", choices=("sensor",), default=None,
                   help="see the views with a real depth camera's errors (noise growing with distance, 1 mm steps, "
                        "lost and flying pixels at depth edges, holes) [default: ideal depth]")
    p.add_argument("--real-rig", action="store_true",
                   help="draw each view's camera height (1.0 to 1.8 m) and tilt (up to 10 degrees) and the true "
                        "table's offset (up to 1 cm) and tilt (up to 5 degrees); each view records its camera and "
                        "table plane")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_render)

    p = sub.add_parser("show", help="plot one sample: depth image beside its 3D mesh")
    p.add_argument("data", help="dataset directory or state store (datasets/crumpled)")
    p.add_argument("--index", type=int, default=0, help="sample index inside the split")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="split [default: all samples]")
    p.add_argument("--out", required=True, help="output PNG file")
    p.set_defaults(func=_show)

    p = sub.add_parser("stats", help="wrinkle, coverage and layer-interpenetration figures of a dataset or state "
                                     "store, and the spread of drawn cloths (JSON)")
    p.add_argument("data", help="dataset directory or state store (datasets/crumpled)")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="split [default: all samples]")
    p.set_defaults(func=_stats)

    p = sub.add_parser("collect", help="run a policy in a gymnasium cloth env and write the states it visits "
                                              "as a dataset (the format of `clothlift generate`)")
    p.add_argument("--env", default="ClothLift-v0", help=f"registered environment id: {', '.join(task_ids())}")
    p.add_argument("--policy", required=True,
                   help="random | scripted (the task's; with --obs-mode mesh_true the oracle) | centre_estimated | "
                        "centre_true | PATH of a stable-baselines3 model .zip")
    p.add_argument("--out", required=True, help="dataset directory (created; rerun the same command to resume)")
    p.add_argument("--samples", type=int, required=True, help="number of states to write")
    p.add_argument("--seed", type=int, default=0, help="collection seed")
    p.add_argument("--obs-mode", choices=OBS_MODES, default=None,
                   help="observation mode (default: mesh_true for random/centre_true, else mesh_estimated)")
    p.add_argument("--env-kwargs", default=None, type=json_object,
                   help='JSON keyword arguments of gymnasium.make, e.g. \'{"height_cap": 0.4}\' [default: none]')
    p.add_argument("--shard-size", type=int, default=50, help="samples per shard file")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel environment processes (data does not depend on it) "
                        "[default: 1; with --ray, every core]")
    add_ray_option(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_collect)
