import pytest
import torch

from estimator.model import ModelConfig, PRESETS, build_model, count_parameters, preset_config


def tiny(**overrides) -> ModelConfig:
    return preset_config("tiny", **{"grid_n": 5, "image_height": 32, "image_width": 32, **overrides})


@pytest.mark.parametrize("arch", ["gat", "mlp"])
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
    x = model.preprocess(torch.full((2, 64, 48), 1.5))
    assert x.shape == (2, 1, 32, 32) and torch.allclose(x, torch.ones_like(x))
    assert model.fill_value == 1.0


def test_thesis_preset_is_the_thesis_model():
    c = preset_config("thesis")
    assert (c.grid_n, c.encoder_depth, c.encoder_width, c.message_steps, c.latent) == (51, 34, 64, 15, 128)
    assert build_model(c).encoder.feature_dim == 512


def test_default_preset_fits_the_checkpoint_limit():
    for arch in ("gat", "mlp"):
        c = preset_config("default", arch)
        assert (c.grid_n, c.message_steps, c.latent) == (21, 15, 128)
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
