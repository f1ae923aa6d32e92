"""Fixtures of the blocks' unit tests: the hand model and the tests' robot."""

from __future__ import annotations

import pytest

from posforce.derivation import numeric_model

from .hand import PHYSICAL, HandModel, hand_model


@pytest.fixture(scope="session")
def hand() -> HandModel:
    """The independent hand computation of the robot (built once)."""
    return hand_model()


@pytest.fixture(scope="session")
def model():
    """The package's numeric model of the tests' robot (not the paper's parameters)."""
    return numeric_model(PHYSICAL)
