"""The refinement's small numeric helpers give exactly what the numpy functions they replace
give (they exist only to be cheaper on a few dozen values)."""

import numpy as np
import pytest

from pipeline import facemesh


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("size", [1, 2, 3, 24, 25, 160])
def test_median_is_numpys(dtype, size):
    rng = np.random.default_rng(size)
    for _ in range(20):
        x = (rng.normal(size=size) * 30).astype(dtype)
        x[rng.integers(size)] = x[0]  # ties
        assert facemesh._median(x.copy()) == float(np.median(x))


def test_band_profile_is_the_mean_of_the_two_darkest_samples():
    import cv2

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (60, 80)).astype(np.float32), (0, 0), 1.5)
    origin, axis = np.array([40.3, 30.1]), np.array([0.96, 0.28])
    normal = np.array([-axis[1], axis[0]])
    u = np.arange(-20.0, 20.0, 0.25)
    prof = facemesh._band_profile(img, origin, axis, normal, u, 3.0)
    v = np.arange(-3.0, 3.0 + 1e-9, 0.5)
    samp = facemesh._sample(img, origin, axis, normal, u, v)
    expected = np.partition(samp, 1, axis=0)[:2].mean(axis=0)
    assert prof.dtype == expected.dtype and np.array_equal(prof, expected)
