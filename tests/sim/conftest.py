import pytest

from marl_restore.grid import load_feeder

from .tiny import write_tiny_feeder


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    return load_feeder(write_tiny_feeder(tmp_path_factory.mktemp("tiny4")))


@pytest.fixture(scope="session")
def ieee123():
    return load_feeder("ieee123", protection="published")


@pytest.fixture(scope="session")
def ieee123_v2():
    return load_feeder("ieee123")
