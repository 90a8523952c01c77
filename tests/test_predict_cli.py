"""``clothlift predict``: a real camera's depth file to a mesh file with the shipped GAT; bad inputs are one line."""

import json

import numpy as np
import pytest
from box_scene import box_depth
from PIL import Image

from clothlift.cli import main
from clothlift.core.camera import DEFAULT_CAMERA, CameraModel

BOXES = [(0.05, -0.03, 0.14, 0.04), (0.0, 0.04, 0.07, 0.1), (-0.08, -0.1, 0.06, 0.02)]
"""A stand-in cloth: flat-topped squares ``(x, y, half side, height)`` (m) on the table."""


def scene_depth(camera: CameraModel, table: float = 0.0) -> np.ndarray:
    """Planar depth ``(H, W)`` float32 (m) of `BOXES` on a table top at z = ``table`` (m)."""
    return box_depth(camera, BOXES, table).numpy()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A depth PNG (millimetres) and .npy (metres) of the scene over a table 5 mm up, its camera and cloth mask."""
    root = tmp_path_factory.mktemp("predict")
    depth = scene_depth(DEFAULT_CAMERA, table=0.005)
    Image.fromarray(np.round(depth * 1000).astype(np.uint16)).save(root / "depth.png")
    np.save(root / "depth.npy", depth)
    (root / "camera.json").write_text(json.dumps(DEFAULT_CAMERA.to_dict()))
    mask = depth < DEFAULT_CAMERA.position[2] - 0.005 - 0.003
    Image.fromarray(mask.astype(np.uint8) * 255).save(root / "mask.png")
    return root


def test_write_camera_round_trips(tmp_path, capsys):
    from clothlift.cli.predict import read_camera
    from estimator.inference.state_estimator import ClothStateEstimator

    assert main(["predict", "--write-camera", str(tmp_path / "camera.json")]) == 0
    camera = read_camera(tmp_path / "camera.json")
    assert camera == ClothStateEstimator.default().camera and camera.view_differences(DEFAULT_CAMERA) == []
    assert CameraModel.from_dict(json.loads((tmp_path / "camera.json").read_text())) == camera


def test_a_depth_png_gives_a_mesh_in_the_tables_frame(files, tmp_path, capsys):
    out = tmp_path / "mesh.npz"
    assert main(["predict", str(files / "depth.png"), "--camera", str(files / "camera.json"), "--out", str(out),
                 "--cloth-side", "0.5"]) == 0
    line = capsys.readouterr().out.strip()
    assert len(line.splitlines()) == 1 and "441 vertices" in line and str(out) in line
    mesh = np.load(out)
    assert set(mesh.files) == {"vertices", "faces", "grid_n", "table_plane", "silhouette_pct", "depth_residual_mm"}
    assert mesh["vertices"].shape == (441, 3) and mesh["vertices"].dtype == np.float32
    assert mesh["faces"].shape == (800, 3) and int(mesh["grid_n"]) == 21
    np.testing.assert_allclose(mesh["table_plane"], [0, 0, 1, 0.005], atol=5e-4)  # the PNG's 1 mm steps
    assert np.isfinite(mesh["silhouette_pct"]) and np.isfinite(mesh["depth_residual_mm"])
    assert np.isfinite(mesh["vertices"]).all() and abs(np.median(mesh["vertices"][:, 2])) < 0.1


def test_an_npy_with_a_mask_gives_an_obj_and_a_picture(files, tmp_path, capsys):
    out, picture = tmp_path / "mesh.obj", tmp_path / "mesh.png"
    assert main(["predict", str(files / "depth.npy"), "--camera", str(files / "camera.json"), "--out", str(out),
                 "--mask", str(files / "mask.png"), "--show", str(picture)]) == 0
    text = out.read_text().splitlines()
    assert sum(t.startswith("v ") for t in text) == 441 and sum(t.startswith("f ") for t in text) == 800
    assert any(t.startswith("# silhouette_pct") for t in text) and picture.stat().st_size > 0


def _bad_inputs(root, tmp):
    """``{name: (argv changes, fragment of the error)}``."""
    Image.fromarray(np.zeros((128, 128), np.uint8)).save(tmp / "grey.png")
    np.save(tmp / "mm.npy", np.load(root / "depth.npy") * 1000)
    np.save(tmp / "int.npy", np.round(np.load(root / "depth.npy") * 1000).astype(np.int32))
    np.save(tmp / "small_mask.npy", np.ones((64, 64), bool))
    camera = DEFAULT_CAMERA.to_dict()
    (tmp / "no_fx.json").write_text(json.dumps({k: v for k, v in camera.items() if k != "fx"}))
    (tmp / "small.json").write_text(json.dumps({**camera, "width": 64, "height": 64}))
    (tmp / "bad.json").write_text("{not json")
    return {"8-bit png": ({"depth": tmp / "grey.png"}, "16-bit"),
            "millimetres in npy": ({"depth": tmp / "mm.npy"}, "millimetres"),
            "integer npy": ({"depth": tmp / "int.npy"}, "float metres"),
            "missing depth": ({"depth": tmp / "none.npy"}, "no depth file"),
            "mask size": ({"--mask": tmp / "small_mask.npy"}, "64x64"),
            "missing camera": ({"--camera": tmp / "none.json"}, "no camera file"),
            "camera fields": ({"--camera": tmp / "no_fx.json"}, "'fx'"),
            "camera json": ({"--camera": tmp / "bad.json"}, "not JSON"),
            "camera size": ({"--camera": tmp / "small.json"}, "64x64"),
            "cloth side": ({"--cloth-side": "0.7"}, "outside 0.25 to 0.6 m"),
            "mesh suffix": ({"--out": tmp / "mesh.txt"}, ".npz or .obj")}


def test_each_bad_input_is_one_line_exit_2_and_writes_nothing(files, tmp_path, capsys):
    for name, (changes, fragment) in _bad_inputs(files, tmp_path).items():
        args = {"depth": files / "depth.png", "--camera": files / "camera.json", "--out": tmp_path / "mesh.npz",
                "--show": tmp_path / "mesh.png", **changes}
        argv = ["predict", str(args.pop("depth"))] + [str(v) for kv in args.items() for v in kv]
        assert main(argv) == 2, name
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("clothlift: error:") and fragment in err, (name, err)
        assert not (tmp_path / "mesh.npz").exists() and not (tmp_path / "mesh.png").exists(), name
        assert not (tmp_path / "mesh.txt").exists(), name
