"""`clothlift train` and `clothlift evaluate`: argparse front ends that parse into `TrainConfig` / `evaluate`.

Handlers import torch lazily, so ``clothlift --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from clothlift.cli.common import HelpFormatter
from estimator.inference.symmetries import COUNTS
from estimator.network.archs import ARCHS, DEFAULT_ARCH
from estimator.network.config import PRESETS


def _override(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set expects KEY=VALUE (e.g. encoder_width=16), got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


class _DeprecatedName(argparse.Action):
    """An option's old name: stores into the new option's ``dest`` and prints a one-line notice to stderr."""

    def __init__(self, option_strings: Sequence[str], dest: str, new_name: str, **kwargs: Any):
        super().__init__(option_strings, dest, **kwargs)
        self.new_name = new_name

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{parser.prog}: {option_string} is deprecated and will be removed; use {self.new_name}",
              file=sys.stderr)
        setattr(namespace, self.dest, values)


def _train(args: argparse.Namespace) -> int:
    from estimator.training.train import TrainConfig, train

    overrides = dict(args.set or [])
    if "mlp_hidden" in overrides:
        overrides["mlp_hidden"] = tuple(overrides["mlp_hidden"])
    given = {"epochs": args.epochs, "batch_size": args.batch_size, "lr": args.lr, "lr_final": args.lr_final,
             "seed": args.seed, "cutout_prob": args.cutout_prob, "cutout_count": args.cutout_count,
             "rotate_prob": args.rotate_prob, "depth_noise_std": args.depth_noise_std,
             "occluder_prob": args.occluder_prob, "missing_prob": args.missing_prob,
             "resample_loss_weight": args.resample_loss_weight, "edge_loss_weight": args.edge_loss_weight,
             "keypoint_loss_weight": args.keypoint_loss_weight,
             "cutout_size": tuple(args.cutout_size) if args.cutout_size else None,
             "max_train_samples": args.max_samples, "device": args.device, "threads": args.threads,
             "sensor_prob": args.sensor_prob, "init_weights": args.init_weights,
             "hold_out_bending": _bending_band(args.hold_out_bending) if args.hold_out_bending else None}
    data = args.data[0] if len(args.data) == 1 else tuple(args.data)
    config = TrainConfig(data=data, out=args.out, arch=args.arch, preset=args.preset,
                         model_overrides=overrides, bf16=args.bf16, canonical_labels=args.canonical_labels,
                         symmetric_loss=args.symmetric_loss, resume=args.resume,
                         progress=not args.no_progress, **{k: v for k, v in given.items() if v is not None})
    path = train(config)
    print(path)
    return 0


def _bending_band(text: str) -> tuple[float, float]:
    """``"LOW:HIGH"`` bending rigidity (N m) -> ``(low, high)``; ValueError saying the form otherwise."""
    try:
        low, high = (float(v) for v in text.split(":"))
    except ValueError as err:
        raise ValueError(f"--hold-out-bending expects LOW:HIGH in N m, e.g. 2.5e-4:1e-3, got {text!r}") from err
    if not 0 <= low <= high:
        raise ValueError(f"--hold-out-bending expects 0 <= LOW <= HIGH, got {text!r}")
    return low, high


def _evaluate(args: argparse.Namespace) -> int:
    import torch

    from estimator.evaluation.evaluate import evaluate, format_table
    from estimator.evaluation.figures import write_figures

    if args.threads is not None:
        torch.set_num_threads(args.threads)

    from estimator.inference.depth_fit import RefineConfig

    fit: bool | RefineConfig = RefineConfig(steps=args.refine_steps) if args.fit == "refine" else args.fit == "fast"
    result = evaluate(args.checkpoint, args.data, args.split, seed=args.seed, max_samples=args.max_samples,
                      batch_size=args.batch_size, device=args.device, table=args.table, fit=fit,
                      symmetries=args.symmetries)
    if args.figures:
        result["figures"] = [str(p) for p in write_figures(args.checkpoint, args.data, args.figures, args.split,
                                                           args.baseline, seed=args.seed)]
    if args.baseline:
        result["baseline"] = evaluate(args.baseline, args.data, args.split, seed=args.seed,
                                      max_samples=args.max_samples, batch_size=args.batch_size, device=args.device,
                                      table=args.table, fit=fit, symmetries=args.symmetries)
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
    else:
        print(format_table(result))
        if "baseline" in result:
            print(format_table(result["baseline"]))
        for path in result.get("figures", []):
            print(f"wrote {path}")
    return 0


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``train`` and ``evaluate`` to the ``clothlift`` CLI's subparsers (each sets ``func``)."""
    p = subparsers.add_parser("train", help="train the depth -> mesh estimator (GAT or MLP baseline)",
                              formatter_class=HelpFormatter)
    p.add_argument("--data", required=True, nargs="+", metavar="DIR",
                   help="dataset directory from `clothlift generate` or `clothlift render`, or several, trained on "
                        "together")
    p.add_argument("--arch", choices=ARCHS, default=DEFAULT_ARCH,
                   help="architecture of the head: the template-mesh GAT or the MLP baseline")
    p.add_argument("--model", dest="arch", choices=ARCHS, action=_DeprecatedName, new_name="--arch", default=None,
                   help="deprecated name of --arch, accepted for one release [default: --arch's]")
    p.add_argument("--out", required=True, help="run directory (checkpoints, metrics.csv, resume state)")
    p.add_argument("--preset", choices=tuple(PRESETS), default="default", help="model preset")
    p.add_argument("--set", action="append", type=_override, metavar="KEY=VALUE",
                   help="override a model config field, e.g. --set encoder_width=16 (repeatable) "
                        "[default: the preset's config]")
    # defaults of None fall back to TrainConfig's (the "[default: X]" in each help; tests/test_cli.py checks them)
    p.add_argument("--epochs", type=int, help="passes over the train split [default: 20]")
    p.add_argument("--batch-size", type=int, help="samples per Adam step [default: 8]")
    p.add_argument("--lr", type=float, help="Adam learning rate before the drop [default: 0.0001]")
    p.add_argument("--lr-final", type=float, help="learning rate for the last half of the epochs [default: 1e-05]")
    p.add_argument("--seed", type=int, help="seed of weights, shuffles and cutout [default: 0]")
    p.add_argument("--cutout-prob", type=float,
                   help="per-image cutout probability, 0 disables cutout [default: 0.5]")
    p.add_argument("--cutout-count", type=int, help="maximum cutout rectangles per image [default: 2]")
    p.add_argument("--cutout-size", type=float, nargs=2, metavar=("MIN", "MAX"),
                   help="cutout rectangle side range, fractions of the image side [default: 0.1 0.3]")
    p.add_argument("--rotate-prob", type=float,
                   help="probability of turning a training sample by random quarter turns about the camera axis "
                        "[default: 0.0]")
    p.add_argument("--depth-noise-std", type=float,
                   help="largest per-image std of Gaussian depth noise on training images, metres; 0: off "
                        "[default: 0.0]")
    p.add_argument("--resample-loss-weight", type=float,
                   help="pixel-resampling GAT: weight of the L1 loss of the meshes it re-samples at; 0: off "
                        "[default: 0.0]")
    p.add_argument("--occluder-prob", type=float,
                   help="probability of an arm reaching in over a training image's cloth (a nearer occluder over "
                        "5 to 30 %% of it) [default: 0.0]")
    p.add_argument("--missing-prob", type=float,
                   help="probability of a training image losing up to 5 %% of its pixels, half at depth edges "
                        "[default: 0.0]")
    p.add_argument("--sensor-prob", type=float,
                   help="probability of a training image being seen by the default depth sensor first (noise "
                        "growing with distance, 1 mm steps, lost and flying pixels at edges, holes) [default: 0.0]")
    p.add_argument("--hold-out-bending", metavar="LOW:HIGH",
                   help="leave out of training and validation the samples whose bending rigidity (N m) lies in "
                        "LOW:HIGH, a band kept for testing [default: keep all]")
    p.add_argument("--init-weights", metavar="CKPT",
                   help="start from this checkpoint's architecture and weights (fine-tuning) [default: fresh "
                        "weights]")
    p.add_argument("--symmetric-loss", action="store_true",
                   help="score each sample against the truth relabelled by the grid symmetry closest to the "
                        "prediction (the square's corners cannot be told apart)")
    p.add_argument("--edge-loss-weight", type=float,
                   help="weight of the mean |edge length / rest - 1| of the prediction; 0: off [default: 0.0]")
    p.add_argument("--keypoint-loss-weight", type=float,
                   help="weight of the L1 of the corners, edge midpoints and centre (TRTM); 0: off [default: 0.0]")
    p.add_argument("--max-samples", type=int, help="use only this many training samples [default: all]")
    p.add_argument("--canonical-labels", action="store_true",
                   help="relabel targets by the grid symmetry closest to the flat template (TRTM)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast: faster on CPUs with AMX or AVX512-BF16, "
                   "slower on others (train warns)")
    p.add_argument("--device", help="torch device, e.g. cpu or cuda [default: cpu]")
    p.add_argument("--threads", type=int,
                   help="torch CPU threads; 1 if another job shares a 2-core CPU [default: all cores]")
    p.add_argument("--resume", action="store_true", help="continue the interrupted run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar or per-epoch lines")
    p.set_defaults(func=_train)

    p = subparsers.add_parser("evaluate", help="l1 / mve / mve_sym / p2s of a checkpoint, clean and occluded",
                              formatter_class=HelpFormatter)
    p.add_argument("--checkpoint", required=True, help="CKPT.safetensors (with CKPT.json beside it)")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--split", choices=("train", "val", "test", "all"), default="test",
                   help="'all': every sample (a dataset no model was trained on)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--figures", metavar="DIR", default=None,
                   help="write the thesis' figures 4.1-4.5 here [default: no figures]")
    p.add_argument("--baseline", metavar="CKPT", default=None,
                   help="an MLP checkpoint: evaluated too, and drawn beside the GAT (Fig. 4.3) [default: none]")
    p.add_argument("--seed", type=int, default=0, help="occlusion and figure-sample seed")
    p.add_argument("--max-samples", type=int, default=None,
                   help="evaluate only the split's first N samples [default: all]")
    p.add_argument("--batch-size", type=int, default=64, help="inference batch size")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads [default: all cores]")
    p.add_argument("--fit", choices=("fast", "refine", "none"), default="fast",
                   help="the fit of the predictions to their depth, as predict(fit=) takes it "
                        "(estimator.inference.depth_fit): 'fast' (predict's default), 'refine' (gradient descent, "
                        "--refine-steps Adam steps, about a second a sample) or 'none' (the network's meshes)")
    p.add_argument("--refine-steps", type=int, default=150, metavar="N", help="Adam steps of --fit refine")
    p.add_argument("--table", choices=("auto", "nominal", "fit"), default="auto",
                   help="where the table is. Each sample is read with its recorded camera and cloth side where "
                        "they differ from the checkpoint's. 'auto': as predict() picks ('fit' for a framing 'cloth' "
                        "checkpoint that records its camera, else 'nominal'). 'nominal': the table top at z = 0 of "
                        "the rig's frame (the frame of the camera's pose); a recorded true table plane is not used "
                        "to predict, only to move the labels into the rig's frame, where the prediction is scored. "
                        "'fit': the plane fitted to each depth image (framing 'cloth' checkpoints), prediction and "
                        "labels both in the table's frame")
    p.add_argument("--symmetries", type=int, choices=COUNTS, default=1,
                   help="average the predictions of the world turned by quarter turns (4) and mirrored (8), as "
                        "predict(symmetries=) does (estimator.inference.symmetries) [default: 1, none]")
    p.set_defaults(func=_evaluate)

