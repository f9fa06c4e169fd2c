import numpy as np
import pytest

from rfcompass.experiments.partition_sim import make_trial


@pytest.fixture
def trial_factory():
    def make(seed=0, **kw):
        return make_trial(np.random.default_rng(seed), **kw)
    return make
