"""Shared fixtures and hypothesis settings for the firmware-model tests."""
from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("firmware", derandomize=True, deadline=None, max_examples=40,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("firmware")

PARAMS_DIR = Path(__file__).resolve().parents[2] / "firmware_model" / "params"
DATA_DIR = Path(__file__).resolve().parent / "data"


@pytest.fixture(params=["pid_runup_low_speed.toml", "pid_runup_high_speed.toml"])
def params_path(request):
    return PARAMS_DIR / request.param
