import pytest
import torch

from estimator.network.encoder import ResNetEncoder


@pytest.mark.parametrize("depth,width,dim", [(18, 8, 64), (34, 8, 64), (50, 4, 128)])
def test_feature_dims(depth, width, dim):
    enc = ResNetEncoder(depth, width).eval()
    assert enc.feature_dim == dim
    with torch.no_grad():
        assert enc(torch.randn(2, 1, 40, 48)).shape == (2, dim)


def test_full_width_resnet34_gives_512_features():
    assert ResNetEncoder(34, 64).feature_dim == 512


def test_unknown_depth_is_refused():
    with pytest.raises(ValueError, match="18, 34, 50"):
        ResNetEncoder(101)
