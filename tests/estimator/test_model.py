import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from clothlift.core.camera import CameraModel
from estimator.network.archs import ARCHS, HEADS, head_class
from estimator.network.config import PRESETS, ModelConfig, preset_config
from estimator.network.heads import Head
from estimator.network.model import build_model, count_parameters


def tiny(**overrides) -> ModelConfig:
    return preset_config("tiny", **{"grid_n": 5, "image_height": 32, "image_width": 32, **overrides})


@pytest.mark.parametrize("arch", ARCHS)
def test_depth_to_mesh_shapes(arch):
    torch.manual_seed(0)
    model = build_model(tiny(arch=arch)).eval()
    with torch.no_grad():
        out = model(0.9 + 0.1 * torch.rand(3, 32, 32))
    assert out.shape == (3, 25, 3) and out.dtype == torch.float32


def test_gat_decodes_every_step_and_mlp_refuses():
    torch.manual_seed(0)
    with torch.no_grad():
        steps = build_model(tiny()).eval()(torch.ones(2, 32, 32), all_steps=True)
        assert steps.shape == (3 + 1, 2, 25, 3)
        with pytest.raises(ValueError, match="GAT"):
            build_model(tiny(arch="mlp"))(torch.ones(2, 32, 32), all_steps=True)


def test_internal_resize_and_normalisation():
    model = build_model(tiny(image_height=64, image_width=48, input_size=32, depth_mean=1.0, depth_std=0.5))
    x, centre = model.preprocess(torch.full((2, 64, 48), 1.5))
    assert x.shape == (2, 1, 32, 32) and torch.allclose(x, torch.ones_like(x)) and centre is None
    assert model.fill_value == 1.0


def test_thesis_preset_is_the_thesis_model():
    c = preset_config("thesis")
    assert (c.grid_n, c.encoder_depth, c.encoder_width, c.message_steps, c.latent) == (51, 34, 64, 15, 128)
    assert build_model(c).encoder.feature_dim == 512


def test_every_arch_name_has_its_head_and_reading_the_names_and_configs_loads_no_torch():
    code = ("import sys, estimator.network.archs, clothlift.cli.train\n"
            "from estimator.network.config import preset_config\n"
            "preset_config('default', 'gat'); preset_config('tiny', 'mlp')\n"
            "assert 'torch' not in sys.modules")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
    for arch in ARCHS:
        head = head_class(arch)
        model = build_model(tiny(arch=arch))
        assert issubclass(head, Head) and model.spec.display_name == arch.upper()  # the figures' titles
        assert type(model.head) is head and model.spec is HEADS[arch]
    assert [a for a, spec in HEADS.items() if spec.message_passing] == ["gat"]
    with pytest.raises(ValueError, match="valid archs"):
        head_class("cnn")


def test_default_preset_fits_the_checkpoint_limit():
    for arch in ARCHS:
        c = preset_config("default", arch)
        assert (c.grid_n, c.message_steps, c.latent, c.framing) == (21, 6, 128, "cloth")
        assert count_parameters(build_model(c)) * 4 < 25e6


def test_bad_configs_are_refused_with_the_valid_names():
    with pytest.raises(ValueError, match="valid presets"):
        preset_config("huge")
    with pytest.raises(ValueError, match="valid fields"):
        preset_config("default", latnet=64)
    with pytest.raises(ValueError, match="arch"):
        ModelConfig(arch="cnn")
    with pytest.raises(ValueError, match="missing"):
        ModelConfig.from_dict({"arch": "gat"})
    assert set(PRESETS) == {"default", "thesis", "tiny"}


def test_config_round_trips_through_a_dict():
    c = preset_config("default", "mlp", mlp_hidden=(64, 32))
    assert ModelConfig.from_dict(c.to_dict()) == c


def top_down_camera(size: int = 32, height: float = 1.0) -> CameraModel:
    """A camera straight above the origin (the scene's orientation), seeing +-0.4 m at the table."""
    f = size / 2 / (0.4 / height)
    return CameraModel(size, size, f, f, size / 2, size / 2, (0.0, 0.0, height))


def test_normalized_projection_matches_the_pinhole_model():
    tilted = ((1.0, 0.0, 0.0), (0.0, -0.8, 0.6), (0.0, -0.6, -0.8))  # tilted works too
    camera = dataclasses.replace(top_down_camera(), world_from_camera=tilted)
    points = np.random.default_rng(0).uniform([-0.3, -0.3, 0.0], [0.3, 0.3, 0.2], (50, 3))
    hom = np.concatenate([points, np.ones((50, 1))], -1) @ camera.normalized_projection().T
    np.testing.assert_allclose((hom[:, :2] / hom[:, 2:] + 1) * 16, camera.project(points), atol=1e-9)


def pixel_model(**overrides):
    camera = top_down_camera()
    return build_model(tiny(pixel_features=4, pixel_projection=tuple(camera.normalized_projection().ravel()),
                            cloth_z0=0.005, depth_mean=1.0, depth_std=0.1, **overrides)).eval(), camera


def test_pixel_features_see_the_depth_under_each_vertex():
    model, camera = pixel_model()
    template = model.template
    depth = torch.ones(1, 32, 32)
    u, v = np.floor(camera.project(template.vertices[12])).astype(int)  # the centre vertex's pixel
    depth[0, v - 1:v + 2, u - 1:u + 2] = 0.9  # a 10 cm bump under the centre vertex only
    with torch.no_grad():
        f, maps, _ = model.features(depth)
        local = model.sample_pixels(maps, torch.from_numpy(template.vertices)[None])
        assert f.shape == (1, model.encoder.feature_dim) and local.shape == (1, 25, 2 * 4 + 1)
        assert local[0, 12, -1].item() == pytest.approx(-1.0, abs=1e-5)      # (0.9 - 1.0) / 0.1
        assert torch.allclose(local[0, [0, 4, 20, 24], -1], torch.zeros(4))  # the corners see the table
        moved = torch.from_numpy(template.vertices[[0]] * 0.0)[None]         # corner vertex moved to the centre
        assert model.sample_pixels(maps, moved)[0, 0, -1].item() == pytest.approx(-1.0, abs=1e-5)
        assert model(depth).shape == (1, 25, 3)


def test_resampling_pixel_features_are_used_and_trainable():
    torch.manual_seed(0)
    model, _ = pixel_model(pixel_resample_every=1)  # tiny: 3 updates, so 2 resamples
    assert len(model.head.resample_in) == 2
    model.train()
    for m in model.head.modules():  # make the decoder and resample weights non-zero, as after training
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.normal_(m.weight, std=0.1)
    loss = model(0.9 + 0.1 * torch.rand(2, 32, 32)).abs().mean()
    loss.backward()
    assert all(w.weight.grad.abs().sum() > 0 for w in model.head.resample_in)


def test_pixel_features_need_a_gat_and_a_projection_and_old_configs_load_without_them():
    with pytest.raises(ValueError, match="arch 'gat'"):
        tiny(arch="mlp", pixel_features=4, pixel_projection=(0.0,) * 12)
    with pytest.raises(ValueError, match="pixel_projection"):
        ModelConfig(pixel_features=4)
    assert tiny(pixel_features=4).pixel_projection is not None  # presets project with the default camera
    old = tiny().to_dict()
    del old["pixel_features"], old["pixel_projection"], old["pixel_resample_every"]  # written before the option
    assert ModelConfig.from_dict(old) == tiny()
