"""Fixtures for the link package's tests: a fake clock and a fake arm (tests/mocks)."""

from pathlib import Path

import pytest

from tests.mocks.fake_arm import FakeArm, FakeClock

TESTS = Path(__file__).resolve().parent.parent


@pytest.fixture
def clock():
    return FakeClock()


@pytest.fixture
def arm():
    return FakeArm()
