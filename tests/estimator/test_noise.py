import numpy as np
import pytest

from estimator.dataset.noise import depth_noise
from estimator.training.train import TrainConfig


def test_each_image_gets_its_own_noise_level_up_to_the_maximum():
    clean = np.full((64, 32, 32), 1.4, dtype=np.float32)
    noisy = depth_noise(clean.copy(), np.random.default_rng(0), 0.004)
    assert noisy.dtype == np.float32 and noisy.shape == clean.shape
    std = (noisy - clean).std(axis=(1, 2))
    assert std.max() < 0.0045 and std.min() < 0.001 < std.max()  # from nearly clean to nearly 4 mm
    assert np.ptp(std) > 0.002  # levels differ between images
    again = depth_noise(clean.copy(), np.random.default_rng(0), 0.004)
    np.testing.assert_array_equal(noisy, again)  # seeded: runs repeat


def test_zero_noise_changes_nothing_and_negative_noise_is_refused():
    clean = np.full((2, 8, 8), 1.4, dtype=np.float32)
    np.testing.assert_array_equal(depth_noise(clean.copy(), np.random.default_rng(0), 0.0), clean)
    with pytest.raises(ValueError, match="max_std must be >= 0"):
        depth_noise(clean, np.random.default_rng(0), -0.001)
    with pytest.raises(ValueError, match="depth_noise_std must be >= 0"):
        TrainConfig(data="d", out="o", depth_noise_std=-0.001)

