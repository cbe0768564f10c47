"""Shared fixtures of the control tests: arms are slow to build (roboticstoolbox), so build them once."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ur5():
    from tomatovision.control.arm import Arm

    return Arm("ur5")


@pytest.fixture(scope="session")
def ur10e():
    from tomatovision.control.arm import Arm

    return Arm("ur10e")
