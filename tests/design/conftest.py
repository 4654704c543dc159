from pathlib import Path

import pytest

from twin.inputs.rig import load_rig

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def reference_rig():
    return load_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
