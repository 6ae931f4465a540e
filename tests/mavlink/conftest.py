import pytest

from tests.mavlink.helpers import Rig, make_rig


@pytest.fixture
def rig() -> Rig:
    return make_rig()
