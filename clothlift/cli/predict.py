"""``clothlift predict``: the cloth mesh from one depth file of a real camera, with a confidence that needs no truth.

::

    clothlift predict --write-camera camera.json          # the checkpoint's training camera, to edit
    clothlift predict depth.png --camera camera.json --out mesh.npz [--mask cloth.png] [--show mesh.png]

Inputs:

- ``DEPTH``: a 16-bit PNG in millimetres (0: missing), or a float ``.npy`` / ``.npz`` (its ``depth`` array, or
  its only one) in metres (0 or NaN: missing); planar depth along the optical axis, ``(H, W)``.
- ``--camera``: JSON of `clothlift.core.camera.CameraModel.to_dict`: ``width``, ``height`` (pixels, the depth's
  size), ``fx``, ``fy``, ``cx``, ``cy`` (pixels; a pixel's centre is at +0.5), ``position`` (m, the optical
  centre in the rig's frame), ``world_from_camera`` (3x3, columns the camera's x right, y down, z forward in the
  rig's frame; straight down is ``[[1, 0, 0], [0, -1, 0], [0, 0, -1]]``), optional ``znear``, ``zfar`` (m) and
  ``fovy_deg`` (ignored). ``--write-camera FILE`` writes the checkpoint's training camera as an example.
- ``--mask``: the cloth's region (PNG or ``.npy``; nonzero: cloth), for clutter on the table: the table is fitted
  to the pixels outside it, and those outside it more than 3 mm (`ABOVE`) over the table (clutter) are missing for
  the estimator.
- ``--table fit`` (default) fits the table plane to the depth and predicts in the table's frame; ``nominal``
  takes the rig's z = 0 as the table.
- ``--symmetries 8`` averages the predictions of the world turned and mirrored through the square's eight
  symmetries (`estimator.inference.symmetries`): 8 network passes.

Output ``--out MESH``: ``.npz`` with ``vertices`` ``(V, 3)`` float32 m in the table's frame (its top at z = 0),
``faces`` ``(F, 3)``, ``grid_n``, ``table_plane`` ``(4,)`` (the plane used, ``(nx, ny, nz, d)`` in the rig's frame),
``silhouette_pct`` and ``depth_residual_mm``, or ``.obj`` (vertices and faces, the confidence in its header).
The confidence: ``silhouette_pct`` is `estimator.evaluation.metrics.silhouette_errors` (the mesh's pixels in the
camera XOR the observed cloth, pixels more than 3 mm over the table, over the observed cloth, per cent);
``depth_residual_mm`` the median over the observed cloth pixels of the distance (mm) from the back-projected
point to the predicted mesh's surface lifted by the cloth's radius (the surface a camera sees).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimator.inference.symmetries import COUNTS

if TYPE_CHECKING:
    from clothlift.core.camera import CameraModel

ABOVE = 0.003
"""Height (m) over the table above which a pixel sees the cloth (or clutter)."""
MAX_DEPTH = 10.0
"""Depth (m) beyond which a float file is taken for millimetres."""
MESH_SUFFIXES = (".npz", ".obj")


def read_array(path: Path, what: str) -> np.ndarray:
    """A 2D array from a PNG (Pillow, its values as stored), ``.npy`` or ``.npz`` (its ``depth`` / ``mask`` array or
    its only one)."""
    if not path.is_file():
        raise FileNotFoundError(2, f"no {what} file", str(path))
    suffix = path.suffix.lower()
    try:
        if suffix == ".png":
            from PIL import Image

            with Image.open(path) as image:
                mode = image.mode
                array = np.asarray(image)
            if what == "depth" and mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise ValueError(f"{path} is a {mode!r} PNG, not a 16-bit depth image in millimetres: write depth as "
                                 "16-bit PNG millimetres or a float .npy in metres")
        elif suffix == ".npy":
            array = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as archive:
                names = list(archive.files)
                name = what if what in names else names[0] if len(names) == 1 else None
                if name is None:
                    raise ValueError(f"{path} holds {names}: name the {what} array {what!r} or keep only it")
                array = archive[name]
        else:
            raise ValueError(f"{path}: a {what} file must be .png, .npy or .npz, not {suffix or 'without a suffix'!r}")
    except (OSError, EOFError) as err:
        raise ValueError(f"{path} is not a readable {suffix} file ({err})") from err
    if what == "mask" and array.ndim == 3:  # a colour or grey-alpha PNG
        array = np.asarray(array.any(axis=-1))
    if array.ndim != 2:
        raise ValueError(f"{path}: a {what} image must be 2D (H, W), got shape {array.shape}")
    return array


def read_depth(path: Path) -> np.ndarray:
    """``(H, W)`` float32 metres, 0 where missing, from a 16-bit PNG of millimetres or a float array of metres."""
    array = read_array(path, "depth")
    if path.suffix.lower() == ".png":
        depth = array.astype(np.float64) / 1000.0
    else:
        if not np.issubdtype(array.dtype, np.floating):
            raise ValueError(f"{path} holds {array.dtype} depth: a .npy / .npz depth is float metres (a 16-bit PNG "
                             "holds millimetres)")
        depth = np.nan_to_num(array.astype(np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        top = float(depth.max(initial=0.0))
        if top > MAX_DEPTH:
            raise ValueError(f"{path} has depth up to {top:g}, over {MAX_DEPTH:g} m: is it millimetres? A .npy / .npz "
                             "depth is in metres (divide by 1000)")
    if (depth < 0).any():
        raise ValueError(f"{path} has negative depth; depth is metres along the optical axis, 0 where missing")
    return depth.astype(np.float32)


def read_camera(path: Path) -> CameraModel:
    """The camera of a `CameraModel.to_dict` JSON file."""
    from clothlift.core.camera import CameraModel

    if not path.is_file():
        raise FileNotFoundError(2, "no camera file", str(path))
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not JSON ({err})") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a JSON object of the camera's fields (clothlift predict --write-camera)")
    required = ("width", "height", "fx", "fy", "cx", "cy", "position")
    missing = [k for k in required if k not in data and not (k == "position" and "pos" in data)]
    if missing:
        raise ValueError(f"{path} lacks the camera fields {missing} (needs {list(required)} and world_from_camera; "
                         "`clothlift predict --write-camera FILE` writes an example)")
    try:
        return CameraModel.from_dict(data)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path} is not a camera description: {' '.join(str(err).split())}") from err


def depth_residual(vertices: np.ndarray, points: np.ndarray, radius: float, chunk: int = 512) -> float:
    """Median distance (m) from the observed cloth points ``(P, 3)`` (m, table frame) to the surface of the mesh
    ``(V, 3)`` lifted by the cloth's ``radius`` (m); NaN without points."""
    import torch

    from clothlift.core.grid import grid_faces
    from estimator.evaluation.metrics import point_to_mesh_distance

    if len(points) == 0:
        return float("nan")
    n = int(round(np.sqrt(len(vertices))))
    mesh = torch.from_numpy((vertices + np.array([0.0, 0.0, radius])).astype(np.float32))[None]
    faces = torch.from_numpy(grid_faces(n).astype(np.int64))
    p = torch.from_numpy(points.astype(np.float32))
    with torch.no_grad():
        distances = torch.cat([point_to_mesh_distance(c[None], mesh, faces)[0] for c in p.split(chunk)])
    return float(distances.median())


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray, header: dict[str, Any]) -> None:
    """Wavefront OBJ: the header as comments, then ``v`` and 1-based ``f`` lines."""
    lines = [f"# {key} {value}" for key, value in header.items()]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def show(path: Path, depth: np.ndarray, covered: np.ndarray, observed: np.ndarray, vertices: np.ndarray,
         faces: np.ndarray, title: str) -> None:
    """The depth (mm) with the outlines of the pixels the mesh covers ``(H, W)`` (red) and of the observed cloth
    ``(H, W)`` (white, dashed), beside the mesh in 3D (cm), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(10, 4.6))
    ax = figure.add_subplot(1, 2, 1)
    image = ax.imshow(np.where(depth > 0, depth * 1000, np.nan), cmap="viridis")
    for mask, colour, style in ((observed, "white", "dashed"), (covered, "red", "solid")):
        if mask.any() and not mask.all():
            ax.contour(mask.astype(float), levels=[0.5], colors=colour, linestyles=style, linewidths=1.2)
    figure.colorbar(image, ax=ax, label="depth (mm)", shrink=0.8)
    ax.set_title("depth; mesh outline (red), observed cloth (white)", fontsize=9)
    ax3 = figure.add_subplot(1, 2, 2, projection="3d")
    cm = vertices * 100
    ax3.plot_trisurf(cm[:, 0], cm[:, 1], cm[:, 2], triangles=faces, cmap="viridis", linewidth=0.1)
    ax3.set_xlabel("x (cm)")
    ax3.set_ylabel("y (cm)")
    ax3.set_zlabel("z (cm)")
    ax3.set_box_aspect((np.ptp(cm[:, 0]), np.ptp(cm[:, 1]), max(np.ptp(cm[:, 2]), 1.0)))
    ax3.set_title("mesh, table frame", fontsize=9)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _predict(args: argparse.Namespace) -> int:
    from clothlift.core.camera import FLAT_TABLE, table_frame
    from clothlift.core.grid import grid_faces
    from clothlift.core.table import TableFitError, camera_in_table_frame, fit_table_plane
    from estimator.evaluation.metrics import rasterize, silhouette_errors
    from estimator.inference.sizes import size_factor
    from estimator.inference.state_estimator import DEFAULT_CHECKPOINT, ClothStateEstimator

    est = ClothStateEstimator.from_checkpoint(args.checkpoint or DEFAULT_CHECKPOINT)
    if args.write_camera:
        if est.camera is None:
            raise ValueError(f"{args.checkpoint} records no training camera to write")
        Path(args.write_camera).write_text(json.dumps(est.camera.to_dict(), indent=1) + "\n")
        print(f"{args.write_camera}: the training camera of {args.checkpoint or DEFAULT_CHECKPOINT}")
        return 0
    if args.depth is None or args.camera is None or args.out is None:
        raise ValueError("give DEPTH, --camera and --out (or --write-camera FILE)")
    out = Path(args.out)
    if out.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"--out {out}: the mesh file must end in {' or '.join(MESH_SUFFIXES)}")
    if args.show is not None and Path(args.show).suffix.lower() != ".png":
        raise ValueError(f"--show {args.show}: the picture must be a .png")
    if args.cloth_side is not None:
        size_factor(args.cloth_side, est.config.cloth_side)  # a side out of range: one line before any reading
    depth = read_depth(Path(args.depth))
    camera = read_camera(Path(args.camera))
    if depth.shape != camera.image_size:
        raise ValueError(f"the depth is {depth.shape[1]}x{depth.shape[0]} pixels but the camera "
                         f"({args.camera}) renders {camera.width}x{camera.height}")
    cloth = None
    if args.mask is not None:
        cloth = read_array(Path(args.mask), "mask") != 0
        if cloth.shape != depth.shape:
            raise ValueError(f"the mask {args.mask} is {cloth.shape[1]}x{cloth.shape[0]} pixels, the depth "
                             f"{depth.shape[1]}x{depth.shape[0]}")
    if args.table == "fit":
        try:
            plane = fit_table_plane(depth, camera, mask=None if cloth is None else ~cloth)
        except TableFitError as err:
            raise TableFitError(f"{err}; or read it with --table nominal (the table at z = 0 of the camera's "
                                "frame)") from err
    else:
        plane = np.asarray(FLAT_TABLE, dtype=np.float64)
    seen_by = camera_in_table_frame(camera, plane)
    heights = seen_by.backproject(depth)[:, 2].reshape(depth.shape)
    valid = depth > 0
    if cloth is not None:  # clutter: off the cloth's region and above the table
        depth = np.where(~cloth & (heights > ABOVE), np.float32(0.0), depth)
    if args.table == "nominal":  # the training camera itself also suits a checkpoint of framing "camera"
        same = est.camera is not None and not est.camera.view_differences(camera)
        vertices = np.asarray(est.predict(depth, None if same else camera, table="nominal",
                                          cloth_side=args.cloth_side, symmetries=args.symmetries))[0]
    else:
        vertices = np.asarray(est.predict(depth, camera, table=plane, cloth_side=args.cloth_side,
                                          symmetries=args.symmetries))[0]
    faces = grid_faces(est.grid_n)
    silhouette = float(silhouette_errors(vertices[None], depth[None], [camera], plane[None], above=ABOVE)[0])
    observed = valid & (depth > 0) & (heights > ABOVE)
    points = seen_by.backproject(depth)[observed.ravel()]
    residual = depth_residual(vertices, points, est.config.cloth_z0) * 1000
    summary = {"vertices": len(vertices), "silhouette_pct": round(silhouette, 2),
               "depth_residual_mm": round(residual, 2), "table": args.table,
               "table_plane": [round(float(v), 6) for v in plane], "observed_pixels": int(observed.sum())}
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".obj":
        write_obj(out, vertices, faces, summary)
    else:
        np.savez(out, vertices=vertices.astype(np.float32), faces=faces, grid_n=np.int64(est.grid_n),
                 table_plane=plane.astype(np.float64), silhouette_pct=np.float64(silhouette),
                 depth_residual_mm=np.float64(residual))
    if args.show is not None:
        rotation, translation = table_frame(plane)
        rig = vertices.astype(np.float64) @ rotation.T + translation
        covered = rasterize(camera.project(rig)[faces], depth.shape)
        show(Path(args.show), depth, covered, observed, vertices, faces,
             f"{args.depth}: silhouette error {silhouette:.1f} %, depth residual {residual:.1f} mm")
    print(f"{out}: {len(vertices)} vertices, silhouette error {silhouette:.1f} %, depth residual {residual:.1f} mm "
          f"(table {args.table}, {int(observed.sum())} cloth pixels)")
    return 0


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Add ``predict`` to the ``clothlift`` CLI's subparsers (it sets ``func``)."""
    p = subparsers.add_parser("predict", help="the cloth mesh from a real camera's depth file (one line summary)",
                              description=__doc__)
    p.add_argument("depth", nargs="?", metavar="DEPTH",
                   help="16-bit PNG of millimetres or float .npy/.npz of metres (0, NaN: missing)")
    p.add_argument("--camera", metavar="CAMERA.json",
                   help="intrinsics and pose (CameraModel.to_dict JSON); needed with DEPTH [default: none]")
    p.add_argument("--cloth-side", type=float, metavar="S", default=None,
                   help="the square cloth's side (m), 0.25 to 0.6 [default: the checkpoint's, 0.5]")
    p.add_argument("--mask", metavar="MASK", default=None,
                   help="PNG or .npy of the cloth's region (nonzero: cloth), for clutter [default: none]")
    p.add_argument("--table", choices=("fit", "nominal"), default="fit",
                   help="fit the table plane to the depth, or take the rig's z = 0")
    p.add_argument("--symmetries", type=int, choices=COUNTS, default=1,
                   help="average the predictions of the world turned by quarter turns (4) and mirrored (8): "
                        "slower, a little closer (estimator.inference.symmetries) [default: 1, none]")
    p.add_argument("--checkpoint", metavar="CKPT", default=None,
                   help="CKPT.safetensors with CKPT.json beside it [default: the shipped GAT]")
    p.add_argument("--out", metavar="MESH", default=None,
                   help="mesh file to write, .npz or .obj; needed with DEPTH [default: none]")
    p.add_argument("--show", metavar="PNG", default=None,
                   help="also draw the depth with the mesh's outline and the mesh in 3D [default: no picture]")
    p.add_argument("--write-camera", metavar="CAMERA.json", default=None,
                   help="write the checkpoint's training camera as an example camera file, and stop "
                        "[default: predict]")
    p.set_defaults(func=_predict)
