"""The test suite, a package so that its helpers import by name from the repository root
(`from tests.mocks.fake_rtde import ...`; pytest's `pythonpath` in pyproject.toml)."""
