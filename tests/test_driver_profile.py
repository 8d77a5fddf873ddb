"""The driver's reference: the rate limiter, against what it promises sample by sample."""
import numpy as np
import pytest

from rig_plant_models.driver_profile import rate_limited


@pytest.mark.parametrize("seed", range(5))
def test_the_rate_limiter_follows_the_shape_at_most_its_rate_a_sample(seed):
    """Each sample moves towards the shape by the shape's own step where that is within the
    rate (landing on it to the bit), else by exactly the rate's step; it starts on the
    shape's first sample and never passes the shape."""
    rng = np.random.default_rng(seed)
    dt, rate = 1e-3, 2.6
    step = rate * dt
    shape = np.cumsum(rng.normal(0.0, 2.0 * step, 3000)) + np.where(
        rng.random(3000) < 0.01, rng.normal(0.0, 0.5, 3000), 0.0)      # with some jumps
    out = rate_limited(shape, dt, rate)
    assert isinstance(out, np.ndarray) and out.dtype == float and out.shape == shape.shape
    assert out[0] == shape[0]
    for i in range(1, len(shape)):
        want = shape[i] - out[i - 1]
        if abs(want) <= step:
            assert out[i] == shape[i], i
        else:
            assert out[i] == out[i - 1] + np.copysign(step, want), i
    assert np.count_nonzero(out != shape) > 100        # the jumps were limited


def test_no_rate_limit_is_the_shape_itself():
    shape = [0.0, 1.0, -2.0]
    for rate in (None, 0.0, -1.0):
        assert rate_limited(shape, 1e-3, rate).tolist() == shape
