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
from clothlift.cli.fields import add_field_flags, fields_of
from estimator.inference.symmetries import COUNTS
from estimator.network.archs import ARCHS
from estimator.network.config import PRESETS
from estimator.training.config import TrainConfig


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


TRAIN_FLAGS_SKIP = ("data", "out", "model_overrides")
"""`TrainConfig` fields that `clothlift train` takes otherwise: ``--data``, ``--out``, ``--set``."""


def _train(args: argparse.Namespace) -> int:
    from estimator.training.train import TrainConfig, train

    overrides = dict(args.set or [])
    if "mlp_hidden" in overrides:
        overrides["mlp_hidden"] = tuple(overrides["mlp_hidden"])
    data = args.data[0] if len(args.data) == 1 else tuple(args.data)
    config = TrainConfig(data=data, out=args.out, model_overrides=overrides, **fields_of(args, args.config_fields))
    path = train(config)
    print(path)
    return 0


def _bending_band(text: str) -> tuple[float, float]:
    """``"LOW:HIGH"`` bending rigidity (N m) -> ``(low, high)``; ValueError saying the form otherwise."""
    try:
        low, high = (float(v) for v in text.split(":"))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expects LOW:HIGH in N m, e.g. 2.5e-4:1e-3, got {text!r}") from err
    if not 0 <= low <= high:
        raise argparse.ArgumentTypeError(f"expects 0 <= LOW <= HIGH, got {text!r}")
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
    p.add_argument("--out", required=True, help="run directory (checkpoints, metrics.csv, resume state)")
    p.add_argument("--set", action="append", type=_override, metavar="KEY=VALUE",
                   help="override a model config field, e.g. --set encoder_width=16 (repeatable) "
                        "[default: the preset's config]")
    names = add_field_flags(p, TrainConfig, skip=TRAIN_FLAGS_SKIP, custom={
        "arch": {"choices": ARCHS},
        "preset": {"choices": tuple(PRESETS)},
        "hold_out_bending": {"type": _bending_band, "metavar": "LOW:HIGH"},
        "max_train_samples": {"flags": ["--max-train-samples", "--max-samples"]},
        "init_weights": {"metavar": "CKPT"}})
    p.add_argument("--model", dest="arch", choices=ARCHS, action=_DeprecatedName, new_name="--arch", default=None,
                   help="deprecated name of --arch, accepted for one release [default: --arch's]")
    p.set_defaults(config_fields=names)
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

