import pytest
import torch

from .toyfeeder import write_toy_feeder


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def toy_feeder(tmp_path_factory):
    return str(write_toy_feeder(tmp_path_factory.mktemp("feeders") / "toy6"))
