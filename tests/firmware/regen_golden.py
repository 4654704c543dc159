"""Regenerate the golden vector pair in tests/firmware/data/ (explicit action only).

    python -m tests.firmware.regen_golden

Review the diff of ``tests/firmware/data/`` before committing: a change
means the datapath's bit-level behaviour changed.
"""
from __future__ import annotations

import shutil
from pathlib import Path

from firmware_model.stimulus import synthetic_adc
from firmware_model.vectors import write_vectors

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "data" / "golden_high_speed"
PARAMS = HERE / "data" / "golden_params.toml"  # frozen: re-tuning the shipped sets must not move the golden pair
TICKS, SEED = 600, 42


def main() -> None:
    """Write ``data/golden_high_speed/{header.json, vectors.csv}``."""
    if GOLDEN.exists():
        shutil.rmtree(GOLDEN)
    adc = synthetic_adc(TICKS, seed=SEED, full_range=True)
    write_vectors(GOLDEN, PARAMS.relative_to(HERE.parents[1]), adc,
                  {"stimulus": "synthetic_full_range", "seed": SEED, "ticks": TICKS,
                   "generator": "tests/firmware/regen_golden.py"})
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
